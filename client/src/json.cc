#include "vo/client/json.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <system_error>

#include "absl/strings/str_cat.h"

namespace vo::client {

std::string JsonQuote(absl::string_view text) {
  std::string out;
  out.reserve(text.size() + 2);
  out.push_back('"');
  for (const char c : text) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\b':
        out += "\\b";
        break;
      case '\f':
        out += "\\f";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), "\\u%04x", static_cast<unsigned>(c));
          out += buf;
        } else {
          out.push_back(c);
        }
    }
  }
  out.push_back('"');
  return out;
}

std::string JsonNumber(double value) {
  if (!std::isfinite(value)) return "null";
  // -0 prints as "-0", valid JSON but surprising in a report.
  if (value == 0.0) value = 0.0;
  // std::to_chars without a format gives the shortest text that parses back
  // to the same double, independent of the locale (unlike printf).
  char buf[64];
  const std::to_chars_result r = std::to_chars(buf, buf + sizeof(buf), value);
  if (r.ec != std::errc()) return "null";  // cannot happen with 64 bytes.
  return std::string(buf, r.ptr);
}

void JsonObject::AddRaw(absl::string_view key, absl::string_view json_value) {
  if (!body_.empty()) body_ += ", ";
  absl::StrAppend(&body_, JsonQuote(key), ": ", json_value);
}

JsonObject& JsonObject::AddInt(absl::string_view key, int64_t value) {
  AddRaw(key, absl::StrCat(value));
  return *this;
}

JsonObject& JsonObject::AddDouble(absl::string_view key, double value) {
  AddRaw(key, JsonNumber(value));
  return *this;
}

JsonObject& JsonObject::AddRounded(absl::string_view key, double value, int decimals) {
  if (std::isfinite(value)) {
    const double scale = std::pow(10.0, decimals);
    value = std::round(value * scale) / scale;
  }
  AddRaw(key, JsonNumber(value));
  return *this;
}

JsonObject& JsonObject::AddOptionalDouble(absl::string_view key,
                                          const std::optional<double>& value) {
  AddRaw(key, value.has_value() ? JsonNumber(*value) : "null");
  return *this;
}

JsonObject& JsonObject::AddString(absl::string_view key, absl::string_view value) {
  AddRaw(key, JsonQuote(value));
  return *this;
}

JsonObject& JsonObject::AddBool(absl::string_view key, bool value) {
  AddRaw(key, value ? "true" : "false");
  return *this;
}

JsonObject& JsonObject::AddNull(absl::string_view key) {
  AddRaw(key, "null");
  return *this;
}

std::string JsonObject::ToString() const { return absl::StrCat("{", body_, "}"); }

}  // namespace vo::client
