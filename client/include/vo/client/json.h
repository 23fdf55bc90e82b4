#ifndef VO_CLIENT_JSON_H_
#define VO_CLIENT_JSON_H_

#include <cstdint>
#include <optional>
#include <string>

#include "absl/strings/string_view.h"

namespace vo::client {

// A flat JSON object written in insertion order on one line, e.g.
//   {"frames": 30, "t_err_pct": 1.25, "r_err_deg_per_m": null}
// It only writes (the CLI prints one summary object); there is no parser.
// Numbers use the shortest text that reads back to the same double; NaN and
// infinities, which JSON cannot carry, are written as null. Keys are not
// checked for duplicates: the caller owns the schema.
class JsonObject {
 public:
  JsonObject& AddInt(absl::string_view key, int64_t value);
  JsonObject& AddDouble(absl::string_view key, double value);
  // Rounded to `decimals` digits after the point first (timings: 3).
  JsonObject& AddRounded(absl::string_view key, double value, int decimals);
  // null when empty.
  JsonObject& AddOptionalDouble(absl::string_view key, const std::optional<double>& value);
  JsonObject& AddString(absl::string_view key, absl::string_view value);
  JsonObject& AddBool(absl::string_view key, bool value);
  JsonObject& AddNull(absl::string_view key);

  bool empty() const { return body_.empty(); }
  // The object, without a trailing newline.
  std::string ToString() const;

 private:
  void AddRaw(absl::string_view key, absl::string_view json_value);
  std::string body_;
};

// A JSON string literal with quotes: escapes '"', '\\' and control characters
// (as \uXXXX or the short forms). Bytes >= 0x80 pass through, so valid UTF-8
// stays valid.
std::string JsonQuote(absl::string_view text);
// Shortest round-trip text of a double ("0.1", "1e-07", "250"); "null" when not
// finite.
std::string JsonNumber(double value);

}  // namespace vo::client

#endif  // VO_CLIENT_JSON_H_
