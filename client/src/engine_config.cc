#include "vo/client/engine_config.h"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <opencv2/core.hpp>
#include <set>
#include <string>
#include <system_error>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "vo/client/json.h"
#include "vo/core/kitti_sequence.h"

namespace vo::client {
namespace {

// One key of the file. A leaf reads and prints one field of the options it
// was built for; a section holds the keys of a nested struct. Parsing and
// printing walk the same tree, so the two cannot disagree about a key.
struct Key {
  std::string name;
  std::function<absl::Status(const cv::FileNode&, const std::string& path)> read;
  std::function<std::string()> print;
  std::vector<Key> children;  // non-empty for a section.
};

absl::Status WrongType(const std::string& path, absl::string_view expected) {
  return absl::InvalidArgumentError(absl::StrCat(path, ": expected ", expected));
}

Key IntKey(std::string name, int* field) {
  return {std::move(name),
          [field](const cv::FileNode& node, const std::string& path) {
            if (!node.isInt()) return WrongType(path, "an integer");
            *field = static_cast<int>(node);
            return absl::OkStatus();
          },
          [field] { return absl::StrCat(*field); },
          {}};
}

Key DoubleKey(std::string name, double* field) {
  return {std::move(name),
          [field](const cv::FileNode& node, const std::string& path) {
            if (!node.isInt() && !node.isReal()) return WrongType(path, "a number");
            const double value = static_cast<double>(node);
            if (!std::isfinite(value)) return WrongType(path, "a finite number");
            *field = value;
            return absl::OkStatus();
          },
          [field] {
            // Keep a '.' so the printed file reads back as a real.
            std::string text = JsonNumber(*field);
            if (text.find_first_of(".en") == std::string::npos) text += ".0";
            return text;
          },
          {}};
}

// cv::FileStorage integers are 32-bit, so a seed may also be a string of
// digits.
Key Uint64Key(std::string name, uint64_t* field) {
  return {std::move(name),
          [field](const cv::FileNode& node, const std::string& path) {
            if (node.isInt()) {
              const int value = static_cast<int>(node);
              if (value < 0) return WrongType(path, "a non-negative integer");
              *field = static_cast<uint64_t>(value);
              return absl::OkStatus();
            }
            if (node.isString()) {
              const std::string text = static_cast<std::string>(node);
              uint64_t value = 0;
              const auto r = std::from_chars(text.data(), text.data() + text.size(), value);
              if (r.ec == std::errc() && r.ptr == text.data() + text.size() && !text.empty()) {
                *field = value;
                return absl::OkStatus();
              }
            }
            return WrongType(path, "a non-negative integer (quoted when above 2^31-1)");
          },
          [field] {
            if (*field <= static_cast<uint64_t>(std::numeric_limits<int>::max())) {
              return absl::StrCat(*field);
            }
            return absl::StrCat("\"", *field, "\"");
          },
          {}};
}

// cv::FileStorage has no boolean type: `true` / `false` arrive as strings,
// and 0 / 1 as integers; both are accepted.
Key BoolKey(std::string name, bool* field) {
  return {std::move(name),
          [field](const cv::FileNode& node, const std::string& path) {
            if (node.isInt()) {
              const int value = static_cast<int>(node);
              if (value != 0 && value != 1) return WrongType(path, "true, false, 0 or 1");
              *field = value == 1;
              return absl::OkStatus();
            }
            if (node.isString()) {
              const std::string text = static_cast<std::string>(node);
              if (text == "true" || text == "false") {
                *field = text == "true";
                return absl::OkStatus();
              }
            }
            return WrongType(path, "true, false, 0 or 1");
          },
          [field] { return std::string(*field ? "true" : "false"); },
          {}};
}

template <typename Enum>
Key EnumKey(std::string name, Enum* field, absl::StatusOr<Enum> (*parse)(absl::string_view)) {
  return {std::move(name),
          [field, parse](const cv::FileNode& node, const std::string& path) {
            if (!node.isString()) return WrongType(path, "a name");
            const std::string text = static_cast<std::string>(node);
            absl::StatusOr<Enum> value = parse(text);
            if (!value.ok()) {
              return absl::InvalidArgumentError(absl::StrCat(path, ": ", value.status().message()));
            }
            *field = *value;
            return absl::OkStatus();
          },
          [field] { return std::string(ToString(*field)); },
          {}};
}

Key Section(std::string name, std::vector<Key> children) {
  return {std::move(name), nullptr, nullptr, std::move(children)};
}

// The schema, bound to `o`.
std::vector<Key> Schema(StereoOdometryOptions* o) {
  FeatureOptions& f = o->features;
  StereoMatchOptions& s = o->stereo;
  DenseStereoOptions& d = o->dense;
  TemporalOptions& t = o->temporal;
  RansacOptions& r = o->ransac;
  RefinementOptions& g = o->refinement;
  KeyframeOptions& k = o->keyframe;
  std::vector<Key> keys;
  keys.push_back(Section("features", {EnumKey("detector", &f.detector, &ParseDetectorType),
                                      IntKey("bucket_width_px", &f.bucket_width_px),
                                      IntKey("bucket_height_px", &f.bucket_height_px),
                                      IntKey("max_features_per_bucket", &f.max_features_per_bucket),
                                      IntKey("fast_threshold", &f.fast_threshold),
                                      IntKey("min_distance_px", &f.min_distance_px),
                                      IntKey("border_px", &f.border_px)}));
  keys.push_back(EnumKey("depth", &o->depth, &ParseDepthSource));
  keys.push_back(Section("stereo", {IntKey("patch_radius_px", &s.patch_radius_px),
                                    IntKey("min_disparity_px", &s.min_disparity_px),
                                    IntKey("max_disparity_px", &s.max_disparity_px),
                                    DoubleKey("max_mean_abs_diff", &s.max_mean_abs_diff),
                                    DoubleKey("uniqueness_ratio", &s.uniqueness_ratio),
                                    DoubleKey("max_lr_error_px", &s.max_lr_error_px)}));
  keys.push_back(Section("dense", {IntKey("num_disparities", &d.num_disparities),
                                   IntKey("block_size", &d.block_size)}));
  keys.push_back(Section(
      "temporal", {EnumKey("matcher", &t.matcher, &ParseTemporalMatcher),
                   IntKey("klt_window_px", &t.klt_window_px),
                   IntKey("klt_pyramid_levels", &t.klt_pyramid_levels),
                   IntKey("klt_max_iterations", &t.klt_max_iterations),
                   DoubleKey("max_circular_error_px", &t.max_circular_error_px),
                   DoubleKey("max_row_error_px", &t.max_row_error_px), DoubleKey("ratio", &t.ratio),
                   BoolKey("warped_templates", &t.warped_templates),
                   DoubleKey("road_below_camera_m", &t.road_below_camera_m)}));
  keys.push_back(
      Section("ransac", {IntKey("max_iterations", &r.max_iterations),
                         DoubleKey("inlier_threshold_px", &r.inlier_threshold_px),
                         DoubleKey("confidence", &r.confidence), Uint64Key("seed", &r.seed)}));
  keys.push_back(
      Section("refinement",
              {IntKey("max_iterations", &g.max_iterations), DoubleKey("huber_px", &g.huber_px),
               DoubleKey("final_inlier_threshold_px", &g.final_inlier_threshold_px)}));
  keys.push_back(Section("keyframe", {DoubleKey("min_translation_m", &k.min_translation_m),
                                      DoubleKey("min_rotation_deg", &k.min_rotation_deg)}));
  SelfCalibrationOptions& c = o->self_calibration;
  keys.push_back(Section("self_calibration",
                         {BoolKey("estimate_disparity_offset", &c.estimate_disparity_offset),
                          DoubleKey("initial_disparity_offset_px", &c.initial_disparity_offset_px),
                          DoubleKey("prior_information", &c.prior_information),
                          DoubleKey("max_disparity_offset_px", &c.max_disparity_offset_px),
                          BoolKey("estimate_radial_distortion", &c.estimate_radial_distortion)}));
  keys.push_back(IntKey("min_inliers", &o->min_inliers));
  keys.push_back(DoubleKey("max_depth_baselines", &o->max_depth_baselines));
  keys.push_back(DoubleKey("max_acceleration_mps2", &o->max_acceleration_mps2));
  keys.push_back(IntKey("num_threads", &o->num_threads));
  return keys;
}

std::string KeyNames(const std::vector<Key>& keys) {
  std::string names;
  for (const Key& key : keys) absl::StrAppend(&names, names.empty() ? "" : ", ", key.name);
  return names;
}

absl::Status ReadMap(const cv::FileNode& map, const std::string& prefix,
                     const std::vector<Key>& keys) {
  std::set<std::string> seen;
  for (cv::FileNodeIterator it = map.begin(); it != map.end(); ++it) {
    const cv::FileNode node = *it;
    const std::string name = node.name();
    const std::string path = prefix.empty() ? name : absl::StrCat(prefix, ".", name);
    if (!seen.insert(name).second) {
      return absl::InvalidArgumentError(absl::StrCat("key '", path, "' appears twice"));
    }
    const Key* key = nullptr;
    for (const Key& candidate : keys) {
      if (candidate.name == name) key = &candidate;
    }
    if (key == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat(
          "unknown key '", path, "' (known keys",
          prefix.empty() ? "" : absl::StrCat(" of ", prefix), ": ", KeyNames(keys), ")"));
    }
    if (!key->children.empty()) {
      if (!node.isMap()) return WrongType(path, "a map of keys");
      if (absl::Status s = ReadMap(node, path, key->children); !s.ok()) return s;
    } else {
      if (absl::Status s = key->read(node, path); !s.ok()) return s;
    }
  }
  return absl::OkStatus();
}

void PrintKeys(const std::vector<Key>& keys, int indent, std::string* out) {
  for (const Key& key : keys) {
    absl::StrAppend(out, std::string(indent, ' '), key.name, ":");
    if (key.children.empty()) {
      absl::StrAppend(out, " ", key.print(), "\n");
    } else {
      absl::StrAppend(out, "\n");
      PrintKeys(key.children, indent + 2, out);
    }
  }
}

absl::Status WithSource(const std::string& source, const absl::Status& status) {
  return absl::Status(status.code(), absl::StrCat(source, ": ", status.message()));
}

}  // namespace

absl::StatusOr<StereoOdometryOptions> ParseEngineOptionsYaml(const std::string& text,
                                                             const std::string& source,
                                                             const StereoOdometryOptions& base) {
  StereoOdometryOptions options = base;
  // cv::FileStorage picks the format of an in-memory text from its first
  // bytes and only recognises YAML by its "%YAML" header.
  std::string yaml = text;
  const absl::string_view head = absl::StripLeadingAsciiWhitespace(text);
  if (!absl::StartsWith(head, "%YAML")) yaml = absl::StrCat("%YAML:1.0\n", text);

  cv::FileStorage storage;
  try {
    if (!storage.open(yaml, cv::FileStorage::READ | cv::FileStorage::MEMORY)) {
      return absl::InvalidArgumentError(absl::StrCat(source, ": not a YAML file"));
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": YAML does not parse: ", e.msg));
  }
  const cv::FileNode root = storage.root();
  if (root.empty() || root.isNone()) return options;  // an empty file sets nothing.
  if (!root.isMap()) {
    return absl::InvalidArgumentError(
        absl::StrCat(source, ": expected a map of option keys at the top level"));
  }
  try {
    if (absl::Status s = ReadMap(root, "", Schema(&options)); !s.ok()) {
      return WithSource(source, s);
    }
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": ", e.msg));
  }
  if (absl::Status s = options.Validate(); !s.ok()) return WithSource(source, s);
  return options;
}

absl::StatusOr<StereoOdometryOptions> LoadEngineOptionsYaml(const std::string& path,
                                                            const StereoOdometryOptions& base) {
  absl::StatusOr<std::string> text = ReadFileToString(path);
  if (!text.ok()) return text.status();
  return ParseEngineOptionsYaml(*text, path, base);
}

std::string FormatEngineOptionsYaml(const StereoOdometryOptions& options) {
  StereoOdometryOptions copy = options;
  std::string out = "%YAML:1.0\n";
  PrintKeys(Schema(&copy), 0, &out);
  return out;
}

void ApplyEngineOptionOverrides(const EngineOptionOverrides& overrides,
                                StereoOdometryOptions* options) {
  if (overrides.detector) options->features.detector = *overrides.detector;
  if (overrides.depth) options->depth = *overrides.depth;
  if (overrides.temporal) options->temporal.matcher = *overrides.temporal;
  if (overrides.num_threads) options->num_threads = *overrides.num_threads;
  if (overrides.max_features_per_bucket) {
    options->features.max_features_per_bucket = *overrides.max_features_per_bucket;
  }
}

}  // namespace vo::client
