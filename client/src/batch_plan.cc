#include "vo/client/batch_plan.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <system_error>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "vo/client/json.h"
#include "vo/client/report.h"

namespace vo::client {
namespace {

namespace fs = std::filesystem;

bool IsSequenceDir(const fs::path& dir) {
  std::error_code ec;
  return fs::is_regular_file(dir / "times.txt", ec);
}

// The folder's own name, also for "seq/" and "./seq".
std::string FolderName(const std::string& dir) {
  fs::path path = fs::path(dir).lexically_normal();
  if (!path.has_filename()) path = path.parent_path();
  std::string name = path.filename().string();
  if (name.empty() || name == "." || name == "..") {
    std::error_code ec;
    name = fs::weakly_canonical(dir, ec).filename().string();
  }
  return name;
}

std::string OrDash(const std::optional<double>& value, const char* format) {
  return value.has_value() ? absl::StrFormat(format, *value) : std::string("-");
}

}  // namespace

absl::StatusOr<std::vector<BatchSequence>> FindBatchSequences(const std::vector<std::string>& dirs,
                                                              const std::string& root) {
  if (dirs.empty() == root.empty()) {
    return absl::InvalidArgumentError("give either --sequences or --root");
  }
  std::vector<BatchSequence> sequences;
  if (!dirs.empty()) {
    for (const std::string& dir : dirs) {
      if (!IsSequenceDir(dir)) {
        return absl::NotFoundError(
            absl::StrCat("'", dir, "' is not a KITTI-layout sequence (no times.txt)"));
      }
      sequences.push_back(BatchSequence{FolderName(dir), dir});
    }
  } else {
    std::error_code ec;
    if (!fs::is_directory(root, ec)) {
      return absl::NotFoundError(absl::StrCat("--root '", root, "' is not a folder"));
    }
    for (const fs::directory_entry& entry : fs::directory_iterator(root, ec)) {
      if (entry.is_directory(ec) && IsSequenceDir(entry.path())) {
        sequences.push_back(BatchSequence{entry.path().filename().string(), entry.path().string()});
      }
    }
    if (ec) return absl::NotFoundError(absl::StrCat("cannot list '", root, "': ", ec.message()));
    std::sort(sequences.begin(), sequences.end(),
              [](const BatchSequence& a, const BatchSequence& b) { return a.name < b.name; });
    if (sequences.empty()) {
      return absl::NotFoundError(
          absl::StrCat("no sequences under '", root, "' (subfolders holding times.txt)"));
    }
  }
  std::map<std::string, std::string> seen;
  for (const BatchSequence& sequence : sequences) {
    auto [it, inserted] = seen.emplace(sequence.name, sequence.dir);
    if (!inserted) {
      return absl::InvalidArgumentError(absl::StrCat("'", it->second, "' and '", sequence.dir,
                                                     "' are both named '", sequence.name,
                                                     "': their pose files would collide"));
    }
  }
  return sequences;
}

std::string BatchOutputPath(const std::string& output_dir, const std::string& name) {
  return (fs::path(output_dir) / (name + ".txt")).string();
}

BatchTotals SumBatch(const std::vector<BatchSequenceReport>& reports, double wall_time_s) {
  BatchTotals totals;
  totals.sequences = static_cast<int>(reports.size());
  totals.wall_time_s = wall_time_s;
  for (const BatchSequenceReport& report : reports) {
    totals.retries += report.retries;
    if (!report.status.ok()) {
      ++totals.failed;
      continue;
    }
    totals.frames += report.frames;
  }
  totals.fps = wall_time_s > 0.0 ? totals.frames / wall_time_s : 0.0;
  return totals;
}

std::string FormatBatchTable(const std::vector<BatchSequenceReport>& reports,
                             const BatchTotals& totals) {
  size_t name_width = 8;
  size_t server_width = 6;
  for (const BatchSequenceReport& report : reports) {
    name_width = std::max(name_width, report.name.size());
    server_width = std::max(server_width, report.server.size());
  }
  const int nw = static_cast<int>(name_width);
  const int sw = static_cast<int>(server_width);
  std::string out = absl::StrFormat("%-*s  %6s  %5s  %7s  %-*s  %7s  %7s  %9s  %8s  %s\n", nw,
                                    "sequence", "frames", "lost", "fps", sw, "server", "retries",
                                    "t_err%", "r_deg/m", "ate_m", "status");
  for (const BatchSequenceReport& r : reports) {
    std::optional<double> t_err, r_err, ate;
    if (r.evaluation.has_value() && r.evaluation->num_segments > 0) {
      t_err = r.evaluation->t_err_pct;
      r_err = r.evaluation->r_err_deg_per_m;
    }
    if (r.evaluation.has_value()) ate = r.evaluation->ate_rmse_m;
    absl::StrAppendFormat(
        &out, "%-*s  %6d  %5d  %7.1f  %-*s  %7d  %7s  %9s  %8s  %s\n", nw, r.name, r.frames,
        r.lost_frames, r.fps, sw, r.server.empty() ? "-" : r.server, r.retries,
        OrDash(t_err, "%.2f"), OrDash(r_err, "%.5f"), OrDash(ate, "%.3f"),
        r.status.ok() ? std::string("ok") : absl::StrCat("FAILED: ", r.status.ToString()));
  }
  absl::StrAppendFormat(&out,
                        "%d sequences, %d failed, %d frames, %d retries; %.1f s, %.1f fps "
                        "aggregate\n",
                        totals.sequences, totals.failed, totals.frames, totals.retries,
                        totals.wall_time_s, totals.fps);
  return out;
}

std::string BatchJson(const std::vector<BatchSequenceReport>& reports, const BatchTotals& totals) {
  std::vector<std::string> items;
  items.reserve(reports.size());
  for (const BatchSequenceReport& r : reports) {
    JsonObject item;
    item.AddString("name", r.name);
    item.AddInt("frames", r.frames);
    item.AddRounded("fps", r.fps, 3);
    item.AddString("server", r.server);
    item.AddInt("retries", r.retries);
    item.AddInt("lost_frames", r.lost_frames);
    item.AddRounded("wall_time_s", r.wall_time_s, 3);
    item.AddString("status", r.status.ok() ? "ok" : "failed");
    if (r.status.ok()) {
      item.AddString("output", r.output);
    } else {
      item.AddString("error", r.status.ToString());
    }
    if (r.evaluation.has_value()) AddEvaluationJson(*r.evaluation, &item);
    items.push_back(item.ToString());
  }
  JsonObject tail;
  tail.AddInt("num_sequences", totals.sequences);
  tail.AddInt("failed", totals.failed);
  tail.AddInt("frames", totals.frames);
  tail.AddInt("retries", totals.retries);
  tail.AddRounded("fps", totals.fps, 3);
  tail.AddRounded("wall_time_s", totals.wall_time_s, 3);
  // JsonObject is flat; the list is spliced in front of its fields.
  return absl::StrCat("{\"sequences\": [", absl::StrJoin(items, ", "), "], ",
                      tail.ToString().substr(1));
}

}  // namespace vo::client
