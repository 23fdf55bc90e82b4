#ifndef VO_CLIENT_RUN_SEQUENCE_H_
#define VO_CLIENT_RUN_SEQUENCE_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "vo/client/report.h"
#include "vo/client/sequence_input.h"
#include "vo/core/evaluation.h"
#include "vo/core/options.h"
#include "vo/core/stereo_odometry.h"

namespace vo::client {

// Called after every tracked frame, on the thread that calls RunSequence.
struct FrameProgress {
  int index = 0;       // frame just tracked.
  int num_frames = 0;  // frames in the sequence.
  double elapsed_s = 0.0;
  double decode_ms = 0.0;
  double track_ms = 0.0;
  const TrackResult* result = nullptr;  // valid during the call only.
};

struct RunSequenceOptions {
  SequenceInputOptions input;
  StereoOdometryOptions engine;
  // Ground truth for the score: this file when set, else the sequence's own
  // (DIR/poses.txt or a KITTI download's poses/NN.txt) when present.
  std::string ground_truth_path;
  // Segment lengths etc. of the score.
  EvaluationOptions evaluation;
  // When set, a per-frame CSV (see StatsCsvRow) is written here as the run
  // goes, so a long run can be watched with `tail -f`.
  std::string stats_csv_path;
  std::function<void(const FrameProgress&)> on_frame;
};

// Runs the engine in process over every frame of a sequence, in order, and
// scores the trajectory when ground truth exists. Everything that can be
// checked before the first frame is: the sequence, the ground truth (which
// must cover every frame) and the engine options, so a bad input fails in
// milliseconds, not after the run.
//
// A frame that cannot be used stops the run with an error naming the frame
// and the file: a corrupt or missing image, a size that does not match the
// calibration, a timestamp that does not increase. A frame where tracking is
// lost is not an error (it is counted in num_lost_frames). Output files other
// than the stats CSV are written by the caller (see WriteRunOutputs).
//
// Single-threaded apart from the engine's own workers
// (options.engine.num_threads).
absl::StatusOr<RunReport> RunSequence(const RunSequenceOptions& options);

}  // namespace vo::client

#endif  // VO_CLIENT_RUN_SEQUENCE_H_
