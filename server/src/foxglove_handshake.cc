#include "foxglove_handshake.h"

#include <algorithm>

#include "absl/strings/str_split.h"
#include "foxglove_messages.h"

namespace vo::server {
namespace {

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string PercentDecode(absl::string_view text) {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    if (text[i] == '%' && i + 2 < text.size() && HexValue(text[i + 1]) >= 0 &&
        HexValue(text[i + 2]) >= 0) {
      out.push_back(static_cast<char>(HexValue(text[i + 1]) * 16 + HexValue(text[i + 2])));
      i += 2;
    } else if (text[i] == '+') {
      out.push_back(' ');
    } else {
      out.push_back(text[i]);
    }
  }
  return out;
}

}  // namespace

bool OffersFoxgloveSubprotocol(const std::vector<std::string>& requested) {
  return std::find(requested.begin(), requested.end(), kFoxgloveSubprotocol) != requested.end();
}

std::string FoxgloveAuthorization(absl::string_view authorization_header,
                                  absl::string_view resource) {
  if (!authorization_header.empty()) return std::string(authorization_header);
  const size_t question = resource.find('?');
  if (question == absl::string_view::npos) return std::string();
  for (absl::string_view pair : absl::StrSplit(resource.substr(question + 1), '&')) {
    if (pair.substr(0, 6) == "token=") return "Bearer " + PercentDecode(pair.substr(6));
  }
  return std::string();
}

}  // namespace vo::server
