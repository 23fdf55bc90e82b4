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

absl::StatusOr<SynthCommandOptions> SynthCommandOptionsFromFlags() {
  SynthCommandOptions options;
  options.output_dir = absl::GetFlag(FLAGS_output);
  if (absl::Status s = RequireFlag("output", options.output_dir); !s.ok()) return s;
  SyntheticSequenceOptions& sequence = options.sequence;
  sequence.num_frames = absl::GetFlag(FLAGS_frames);
  sequence.seed = absl::GetFlag(FLAGS_seed);
  sequence.frame_rate_hz = absl::GetFlag(FLAGS_frame_rate_hz);
  sequence.num_vehicles = absl::GetFlag(FLAGS_vehicles);
  absl::StatusOr<SyntheticTrajectory> trajectory =
      ParseSyntheticTrajectory(absl::GetFlag(FLAGS_trajectory));
  if (!trajectory.ok()) {
    return UsageError(absl::StrCat("--trajectory: ", trajectory.status().message()));
  }
  sequence.trajectory = *trajectory;
  if (absl::Status s = sequence.Validate(); !s.ok()) return UsageError(s.message());
  return options;
}

absl::Status CliSynth() { return ParseThenRun(SynthCommandOptionsFromFlags, RunSynthCommand); }

absl::Status RunSynthCommand(const SynthCommandOptions& options) {
  const SyntheticSequenceOptions& sequence = options.sequence;
  LOG(INFO) << "synth: rendering " << sequence.num_frames << " frames of '"
            << ToString(sequence.trajectory) << "' (seed " << sequence.seed << ", "
            << sequence.frame_rate_hz << " Hz, " << sequence.num_vehicles << " vehicles) to "
            << options.output_dir;
  if (absl::Status s = WriteSyntheticSequence(options.output_dir, sequence); !s.ok()) return s;
  std::cout << "wrote " << options.output_dir << " (" << sequence.num_frames
            << " frames, trajectory " << ToString(sequence.trajectory) << ", seed " << sequence.seed
            << ")\n";
  return absl::OkStatus();
}

}  // namespace vo::client
