#ifndef VO_CLIENT_ENGINE_CONFIG_H_
#define VO_CLIENT_ENGINE_CONFIG_H_

#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/core/options.h"

namespace vo::client {

// Engine options as YAML (read with OpenCV's cv::FileStorage). The file
// mirrors vo::StereoOdometryOptions: nested structs are maps, enums are their
// CLI names, every key is optional and a missing key keeps the default:
//
//   features: {detector: fast, max_features_per_bucket: 6}
//   depth: sgbm            # sparse | bm | sgbm
//   temporal: {matcher: klt, klt_window_px: 13}
//   ransac: {max_iterations: 200, seed: 42}
//   num_threads: 2
//
// FormatEngineOptionsYaml() prints every key with its value. The "%YAML:1.0"
// header that OpenCV writes is optional. Unknown or repeated keys, a wrong
// type (a map where a number is expected, 2.5 for an integer) or a bad enum
// name give InvalidArgument naming the key ("features.detector"), and the
// result must pass StereoOdometryOptions::Validate(). Integers are 32-bit in
// cv::FileStorage; write a larger ransac.seed as a quoted string
// ("12345678901").
//
// `source` names the text in messages (usually the file path); `base` gives
// the values of keys the text does not set.
absl::StatusOr<StereoOdometryOptions> ParseEngineOptionsYaml(
    const std::string& text, const std::string& source = "engine options",
    const StereoOdometryOptions& base = {});
// Reads `path` and parses it; NotFound when it does not exist.
absl::StatusOr<StereoOdometryOptions> LoadEngineOptionsYaml(const std::string& path,
                                                            const StereoOdometryOptions& base = {});

// All fields, one per line, nested as in the file format; reads back to the
// same options with ParseEngineOptionsYaml.
std::string FormatEngineOptionsYaml(const StereoOdometryOptions& options);

// The options the CLI sets one by one (--detector, --depth, --temporal,
// --num_threads, --max_features_per_bucket); they win over the YAML file.
struct EngineOptionOverrides {
  std::optional<DetectorType> detector;
  std::optional<DepthSource> depth;
  std::optional<TemporalMatcher> temporal;
  std::optional<int> num_threads;
  std::optional<int> max_features_per_bucket;
};
void ApplyEngineOptionOverrides(const EngineOptionOverrides& overrides,
                                StereoOdometryOptions* options);

}  // namespace vo::client

#endif  // VO_CLIENT_ENGINE_CONFIG_H_
