#include "auth.h"

#include <openssl/crypto.h>
#include <openssl/sha.h>

#include <fstream>
#include <set>
#include <sstream>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace vo::server {
namespace {

// gRPC metadata values are printable ASCII; a token outside it could never
// arrive, so refuse it when the file is read rather than never matching.
bool IsPrintableAscii(absl::string_view s) {
  for (char c : s) {
    if (c < 0x21 || c > 0x7e) return false;
  }
  return true;
}

}  // namespace

TokenTable::Digest TokenTable::Sha256(absl::string_view text) {
  Digest digest;
  SHA256(reinterpret_cast<const unsigned char*>(text.data()), text.size(), digest.data());
  return digest;
}

absl::StatusOr<TokenTable> TokenTable::Parse(absl::string_view text) {
  TokenTable table;
  std::set<Digest> seen;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);  // also drops a CR of CRLF files
    if (line.empty() || absl::StartsWith(line, "#")) continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    // Messages name the line and the principal, never the token.
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          "line ", line_number, ": expected 'principal token', got ", fields.size(), " fields"));
    }
    const absl::string_view principal = fields[0];
    const absl::string_view token = fields[1];
    if (!IsPrintableAscii(principal) || !IsPrintableAscii(token)) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": principal and token must be printable ASCII"));
    }
    if (token.size() < kMinTokenLength) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": the token of principal '", principal, "' has ",
                       token.size(), " characters, at least ", kMinTokenLength, " required"));
    }
    Digest digest = Sha256(token);
    if (!seen.insert(digest).second) {
      return absl::InvalidArgumentError(
          absl::StrCat("line ", line_number, ": the token of principal '", principal,
                       "' is already used on an earlier line (a token must name one principal)"));
    }
    table.entries_.push_back(Entry{std::string(principal), digest});
  }
  if (table.entries_.empty()) {
    return absl::InvalidArgumentError("no 'principal token' lines (every call would be refused)");
  }
  return table;
}

absl::StatusOr<TokenTable> TokenTable::LoadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot read '", path, "'"));
  std::stringstream text;
  text << in.rdbuf();
  absl::StatusOr<TokenTable> table = Parse(text.str());
  if (!table.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": ", table.status().message()));
  }
  return table;
}

absl::StatusOr<std::string> TokenTable::Authenticate(absl::string_view authorization) const {
  constexpr absl::string_view kScheme = "bearer ";
  if (authorization.size() <= kScheme.size() ||
      !absl::EqualsIgnoreCase(authorization.substr(0, kScheme.size()), kScheme)) {
    return absl::UnauthenticatedError("the authorization metadata is not 'Bearer <token>'");
  }
  const absl::string_view token = absl::StripAsciiWhitespace(authorization.substr(kScheme.size()));
  const Digest digest = Sha256(token);
  // Compare against every entry and remember the match without branching on
  // secret data, so the time does not depend on which entry (if any)
  // matches. Tokens are unique, so at most one entry matches.
  size_t match = entries_.size();
  for (size_t i = 0; i < entries_.size(); ++i) {
    const size_t equal =
        CRYPTO_memcmp(entries_[i].digest.data(), digest.data(), digest.size()) == 0 ? 1 : 0;
    // equal ? i : match, as arithmetic.
    const size_t mask = static_cast<size_t>(0) - equal;
    match = (i & mask) | (match & ~mask);
  }
  if (match == entries_.size()) return absl::UnauthenticatedError("unknown bearer token");
  return entries_[match].principal;
}

}  // namespace vo::server
