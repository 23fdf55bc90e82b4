// vo_client synth: renders a synthetic stereo sequence in KITTI layout.

#include <glog/logging.h>

#include <iostream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "commands.h"
#include "flags.h"
#include "vo/sim/synthetic_sequence.h"

namespace vo::client {

int RunSynthCommand() {
  constexpr absl::string_view kCommand = "synth";
  const std::string output = absl::GetFlag(FLAGS_output);
  if (absl::Status s = RequireFlag("output", output); !s.ok()) {
    return UsageError(kCommand, s.message());
  }
  SyntheticSequenceOptions options;
  options.num_frames = absl::GetFlag(FLAGS_frames);
  options.seed = absl::GetFlag(FLAGS_seed);
  options.frame_rate_hz = absl::GetFlag(FLAGS_frame_rate_hz);
  options.num_vehicles = absl::GetFlag(FLAGS_vehicles);
  absl::StatusOr<SyntheticTrajectory> trajectory =
      ParseSyntheticTrajectory(absl::GetFlag(FLAGS_trajectory));
  if (!trajectory.ok()) {
    return UsageError(kCommand, absl::StrCat("--trajectory: ", trajectory.status().message()));
  }
  options.trajectory = *trajectory;
  if (absl::Status s = options.Validate(); !s.ok()) return UsageError(kCommand, s.message());

  LOG(INFO) << "synth: rendering " << options.num_frames << " frames of '"
            << ToString(options.trajectory) << "' (seed " << options.seed << ", "
            << options.frame_rate_hz << " Hz, " << options.num_vehicles << " vehicles) to "
            << output;
  if (absl::Status s = WriteSyntheticSequence(output, options); !s.ok()) {
    return Failure(kCommand, s);
  }
  std::cout << "wrote " << output << " (" << options.num_frames << " frames, trajectory "
            << ToString(options.trajectory) << ", seed " << options.seed << ")\n";
  return kExitOk;
}

}  // namespace vo::client
