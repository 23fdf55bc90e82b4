#ifndef VO_CLIENT_BATCH_PLAN_H_
#define VO_CLIENT_BATCH_PLAN_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "vo/core/evaluation.h"

namespace vo::client {

// One sequence of a batch: a KITTI-layout folder and the name its outputs
// take (the folder's own name).
struct BatchSequence {
  std::string name;
  std::string dir;
};

// The sequences of `vo_client batch`: the folders listed in `dirs`, in that
// order, or, when `dirs` is empty, every direct subfolder of `root` that holds
// a times.txt, sorted by name. NotFound for a listed folder without
// times.txt, a missing root, or a root without sequences; InvalidArgument
// when both or neither are given, or when two sequences share a folder name
// (their pose files would overwrite each other).
absl::StatusOr<std::vector<BatchSequence>> FindBatchSequences(const std::vector<std::string>& dirs,
                                                              const std::string& root);

// OUTPUT_DIR/<name>.txt.
std::string BatchOutputPath(const std::string& output_dir, const std::string& name);

// What became of one sequence.
struct BatchSequenceReport {
  std::string name;
  std::string dir;
  std::string output;  // pose file (written only when status is OK)
  absl::Status status;
  int frames = 0;
  int lost_frames = 0;
  double fps = 0.0;          // of the attempt that finished
  double wall_time_s = 0.0;  // of the attempt that finished
  std::string server;        // HOST:PORT of the attempt that finished (or the last one)
  int retries = 0;           // attempts - 1
  std::optional<EvaluationResult> evaluation;  // when ground truth exists
};

// Totals over a batch.
struct BatchTotals {
  int sequences = 0;
  int failed = 0;
  int frames = 0;
  int retries = 0;
  double wall_time_s = 0.0;
  double fps = 0.0;  // frames of finished sequences / batch wall time
};
BatchTotals SumBatch(const std::vector<BatchSequenceReport>& reports, double wall_time_s);

// A table for people, one row per sequence and a total row, ending in '\n':
//   sequence  frames  lost  fps  server  retries  t_err%  r_err°/m  ate_m
//   status
std::string FormatBatchTable(const std::vector<BatchSequenceReport>& reports,
                             const BatchTotals& totals);

// One JSON line (no newline): {"sequences": [{"name", "frames", "fps",
// "server", "retries", "lost_frames", "status", "output" | "error", then the
// score fields of `vo_client run` when ground truth exists}, ...],
// "num_sequences", "failed", "frames", "retries", "fps", "wall_time_s"}.
std::string BatchJson(const std::vector<BatchSequenceReport>& reports, const BatchTotals& totals);

}  // namespace vo::client

#endif  // VO_CLIENT_BATCH_PLAN_H_
