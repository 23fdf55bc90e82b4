// vo_client <command> [--flag=value ...]
//
// Thin main: picks the command, checks that every flag exists, applies to the
// command and has a parseable value (a usage error, exit 2, not absl's exit 1),
// hands the flags to absl::ParseCommandLine and calls the command. Exit codes:
// 0 ok, 1 failure, 2 usage error.

#include <glog/logging.h>

#include <algorithm>
#include <cstdio>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <string>
#include <vector>

#include "absl/flags/commandlineflag.h"
#include "absl/flags/parse.h"
#include "absl/flags/reflection.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "commands.h"
#include "flags.h"
#include "vo/sim/synthetic_sequence.h"

#ifndef VO_VERSION
#define VO_VERSION "unknown"
#endif
#ifndef VO_CLIENT_HAS_GRPC
#define VO_CLIENT_HAS_GRPC 0
#endif

namespace vo::client {
namespace {

struct FlagUse {
  const char* name;
  bool required = false;
  // Replaces the flag's generic help for this command when set.
  const char* help = nullptr;
};

struct Command {
  const char* name;
  const char* synopsis;
  const char* summary;
  int (*run)();
  std::vector<FlagUse> flags;
  // gRPC commands take every vo_client flag, including those defined in the
  // service's own stream_*.cc / grpc_*.cc files.
  bool grpc = false;
  const char* notes = nullptr;
};

const std::vector<FlagUse>& EngineFlags() {
  static const auto* flags =
      new std::vector<FlagUse>{{"config"},   {"detector"},    {"depth"},
                               {"temporal"}, {"num_threads"}, {"max_features_per_bucket"}};
  return *flags;
}

std::vector<FlagUse> Concat(std::vector<FlagUse> a, const std::vector<FlagUse>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

const std::vector<Command>& Commands() {
  static const auto* commands = new std::vector<Command>{
      {"run", "--sequence=DIR [flags]",
       "run the engine in process on a sequence; score it when ground truth "
       "exists",
       &RunRunCommand,
       Concat({{"sequence", true},
               {"calib"},
               {"camera"},
               {"gt", false,
                "ground-truth trajectory (KITTI or TUM); default DIR/poses.txt, "
                "or "
                "dataset/poses/NN.txt for dataset/sequences/NN"},
               {"lengths"},
               {"output", false, "write the estimated trajectory here (see --format)"},
               {"format"},
               {"stats"},
               {"plot"},
               {"json", false,
                "print one JSON object as the last stdout line: frames, "
                "lost_frames, "
                "median_ms_per_frame, median_decode_ms, fps, and with ground "
                "truth "
                "segments, t_err_pct, r_err_deg_per_m (null when segments == 0), "
                "ate_rmse_m, ate_aligned_rmse_m, final_err_m"},
               {"print_config"}},
              EngineFlags()),
       false,
       "A frame that cannot be used (corrupt or missing image, wrong size) "
       "stops the run "
       "with exit 1 and a message naming the file; no outputs are written "
       "then. Losing "
       "track is not an error: such frames are counted as lost_frames."},
      {"eval",
       "--gt=FILE --estimate=FILE [flags]",
       "score an estimated trajectory against ground truth (KITTI devkit "
       "metric, ATE)",
       &RunEvalCommand,
       {{"gt", true, "ground-truth trajectory (KITTI or TUM format)"},
        {"estimate", true},
        {"lengths"},
        {"json", false,
         "print one JSON object as the last stdout line: frames, segments, "
         "t_err_pct, "
         "r_err_deg_per_m (null when segments == 0), ate_rmse_m, "
         "ate_aligned_rmse_m, "
         "final_err_m"}}},
      {"plot",
       "--estimate=FILE --output=FILE.png [--gt=FILE]",
       "draw a trajectory (and its ground truth) as a PNG, top view with metre "
       "axes",
       &RunPlotCommand,
       {{"estimate", true},
        {"gt", false, "ground-truth trajectory to draw beside it (adds an error panel)"},
        {"output", true, "PNG file to write"}}},
      {"synth",
       "--output=DIR [flags]",
       "render a synthetic stereo sequence with exact ground truth in KITTI "
       "layout",
       &RunSynthCommand,
       {{"output", true, "folder to write the sequence to (created)"},
        {"frames"},
        {"seed"},
        {"trajectory", false, nullptr},
        {"frame_rate_hz"},
        {"vehicles"}}},
      {"stream", "--server=HOST:PORT --sequence=DIR [flags]",
       "stream a sequence to vo_server over gRPC and get poses back", &RunStreamCommand,
       Concat({{"sequence"},
               {"calib"},
               {"camera"},
               {"gt"},
               {"lengths"},
               {"output"},
               {"format"},
               {"stats", false,
                "per-frame CSV, as run writes it; decode_ms and track_ms are the "
                "server's (decoding the frame, Track())"},
               {"plot"},
               {"json"}},
              EngineFlags()),
       true},
      {"watch",
       "--server=HOST:PORT --session=ID",
       "follow a live session on vo_server",
       &RunWatchCommand,
       {{"output", false,
         "write the watched poses here (see --format), also those received "
         "before a watch that fails"},
        {"format"},
        {"stats", false,
         "per-frame CSV of the watched poses, the columns of run --stats with the server's "
         "decode and Track() times"},
        {"json"}},
       true},
      {"sessions",
       "--server=HOST:PORT",
       "list the sessions of vo_server",
       &RunSessionsCommand,
       {{"json"}},
       true},
      {"batch", "--servers=HOST:PORT,... --sequences=DIR,... --output_dir=DIR",
       "run many sequences over several vo_server instances, with failover", &RunBatchCommand,
       Concat({{"camera"}, {"calib"}, {"gt"}, {"lengths"}, {"format"}, {"json"}}, EngineFlags()),
       true},
      {"health",
       "--server=HOST:PORT",
       "check vo_server's health service; exit 0 only when SERVING",
       &RunHealthCommand,
       {},
       true},
  };
  return *commands;
}

const Command* FindCommand(absl::string_view name) {
  for (const Command& command : Commands()) {
    if (name == command.name) return &command;
  }
  return nullptr;
}

// Flags of vo_client itself, as opposed to absl's built-ins (--flagfile, ...).
bool IsClientFlag(const absl::CommandLineFlag& flag) {
  return absl::StrContains(flag.Filename(), "client/src/");
}

// Flags defined by the gRPC service's files.
bool IsGrpcFileFlag(const absl::CommandLineFlag& flag) {
  const std::string file = flag.Filename();
  return absl::StrContains(file, "client/src/stream_") ||
         absl::StrContains(file, "client/src/grpc_");
}

const FlagUse* FindUse(const Command& command, absl::string_view name) {
  for (const FlagUse& use : command.flags) {
    if (name == use.name) return &use;
  }
  return nullptr;
}

bool Applies(const Command& command, const absl::CommandLineFlag& flag) {
  if (FindUse(command, flag.Name()) != nullptr) return true;
  return command.grpc && IsClientFlag(flag);
}

// What the value of a flag looks like in the help ("--sequence=DIR").
std::string ValueName(const absl::CommandLineFlag& flag) {
  static const auto* names =
      new std::vector<std::pair<std::string, std::string>>{{"sequence", "DIR"},
                                                           {"calib", "STEREO.yaml"},
                                                           {"camera", "gray|color"},
                                                           {"config", "OPTIONS.yaml"},
                                                           {"detector", "fast|gftt|orb|sift"},
                                                           {"depth", "sparse|bm|sgbm"},
                                                           {"temporal", "klt|descriptor"},
                                                           {"num_threads", "N"},
                                                           {"max_features_per_bucket", "N"},
                                                           {"gt", "FILE"},
                                                           {"estimate", "FILE"},
                                                           {"lengths", "M,M,..."},
                                                           {"output", "PATH"},
                                                           {"format", "kitti|tum"},
                                                           {"stats", "FILE.csv"},
                                                           {"plot", "FILE.png"},
                                                           {"frames", "N"},
                                                           {"seed", "S"},
                                                           {"trajectory", "NAME"},
                                                           {"frame_rate_hz", "HZ"},
                                                           {"vehicles", "N"},
                                                           {"tls_ca", "CA.pem"},
                                                           {"tls_cert", "CERT.pem"},
                                                           {"tls_key", "KEY.pem"},
                                                           {"auth_token_file", "FILE"}};
  if (flag.IsOfType<bool>()) return "";
  for (const auto& [name, value] : *names) {
    if (flag.Name() == name) return "=" + value;
  }
  return "=VALUE";
}

// Greedy word wrap at 80 columns, every line indented by `indent` spaces.
std::string Wrap(absl::string_view text, int indent) {
  constexpr int kWidth = 80;
  std::string out;
  int column = 0;
  for (absl::string_view word : absl::StrSplit(text, ' ', absl::SkipEmpty())) {
    if (column > indent && column + 1 + static_cast<int>(word.size()) > kWidth) {
      out += "\n";
      column = 0;
    }
    if (column == 0) {
      out.append(indent, ' ');
      column = indent;
    } else {
      out += ' ';
      ++column;
    }
    absl::StrAppend(&out, word);
    column += static_cast<int>(word.size());
  }
  return out + "\n";
}

std::string FlagLine(const absl::CommandLineFlag& flag, const FlagUse* use) {
  std::string help = use != nullptr && use->help != nullptr ? use->help : flag.Help();
  if (flag.Name() == "trajectory") {
    absl::StrAppend(&help, ": ", SyntheticTrajectoryNames());
  }
  const std::string default_value = flag.DefaultValue();
  if (use != nullptr && use->required) {
    absl::StrAppend(&help, " (required)");
  } else if (!default_value.empty() && default_value != "false" && default_value != "0") {
    absl::StrAppend(&help, " (default: ", default_value, ")");
  }
  return absl::StrCat("  --", flag.Name(), ValueName(flag), "\n", Wrap(help, 6));
}

std::vector<absl::CommandLineFlag*> SortedClientFlags() {
  std::vector<absl::CommandLineFlag*> flags;
  for (const auto& [name, flag] : absl::GetAllFlags()) {
    if (IsClientFlag(*flag)) flags.push_back(flag);
  }
  std::sort(flags.begin(), flags.end(),
            [](const absl::CommandLineFlag* a, const absl::CommandLineFlag* b) {
              return a->Name() < b->Name();
            });
  return flags;
}

std::string ExitCodesText() {
  return Wrap(
      "Exit codes: 0 ok, 1 failure (bad input file, failed run), 2 usage error "
      "(unknown command or flag, missing required flag, bad flag value). "
      "Progress and logs go to stderr, data to stdout.",
      0);
}

std::string GeneralHelp() {
  std::string text =
      absl::StrCat("vo_client ", VO_VERSION,
                   ": stereo visual odometry on KITTI-layout sequences (stereo-vo)\n\n"
                   "Usage: vo_client <command> [--flag=value ...]\n"
                   "       vo_client <command> --help    the flags of one command\n"
                   "       vo_client --version\n\nCommands:\n");
  for (const Command& command : Commands()) {
    absl::StrAppendFormat(&text, "  %-9s %s%s\n", command.name, command.summary,
                          command.grpc && !VO_CLIENT_HAS_GRPC ? " (not in this build)" : "");
  }
  absl::StrAppend(&text, "\nFlags:\n");
  for (const absl::CommandLineFlag* flag : SortedClientFlags()) {
    absl::StrAppend(&text, FlagLine(*flag, nullptr));
  }
  absl::StrAppend(&text, "\n", ExitCodesText());
  return text;
}

std::string CommandHelp(const Command& command) {
  std::string text = absl::StrCat("vo_client ", command.name, ": ", command.summary, "\n\n",
                                  "Usage: vo_client ", command.name, " ", command.synopsis, "\n");
  if (command.grpc && !VO_CLIENT_HAS_GRPC) {
    absl::StrAppend(&text, "\nThis vo_client was built without the gRPC service.\n");
  }
  absl::StrAppend(&text, "\nFlags:\n");
  std::vector<std::string> listed;
  for (const FlagUse& use : command.flags) {
    const absl::CommandLineFlag* flag = absl::FindCommandLineFlag(use.name);
    if (flag == nullptr) continue;
    absl::StrAppend(&text, FlagLine(*flag, &use));
    listed.push_back(use.name);
  }
  if (command.grpc) {
    for (const absl::CommandLineFlag* flag : SortedClientFlags()) {
      if (IsGrpcFileFlag(*flag) &&
          std::find(listed.begin(), listed.end(), flag->Name()) == listed.end()) {
        absl::StrAppend(&text, FlagLine(*flag, nullptr));
      }
    }
  }
  if (command.name == std::string("synth")) {
    absl::StrAppend(&text, "\nTrajectories: ", SyntheticTrajectoryNames(), "\n");
  }
  if (command.notes != nullptr) absl::StrAppend(&text, "\n", Wrap(command.notes, 0));
  absl::StrAppend(&text, "\n", ExitCodesText());
  return text;
}

std::string VersionText() {
  return absl::StrCat("vo_client ", VO_VERSION, " (OpenCV ", CV_VERSION, ", gRPC commands ",
                      VO_CLIENT_HAS_GRPC ? "built" : "not built", ")\n");
}

enum class ArgsAction { kRun, kHelp, kVersion };

// Checks the arguments after the command word without setting anything that
// absl::ParseCommandLine would not set the same way. InvalidArgument is a
// usage error.
absl::StatusOr<ArgsAction> CheckArgs(const Command& command, const std::vector<std::string>& args) {
  ArgsAction action = ArgsAction::kRun;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg == "--") {
      if (i + 1 < args.size()) {
        return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", args[i + 1], "'"));
      }
      break;
    }
    if (arg.size() < 2 || arg[0] != '-') {
      return absl::InvalidArgumentError(
          absl::StrCat("unexpected argument '", arg, "' (flags are written --name=value)"));
    }
    absl::string_view body(arg);
    body.remove_prefix(absl::StartsWith(body, "--") ? 2 : 1);
    const size_t eq = body.find('=');
    const absl::string_view name = body.substr(0, eq);
    const bool has_value = eq != absl::string_view::npos;
    const std::string value = has_value ? std::string(body.substr(eq + 1)) : std::string();

    if (name == "help" || name == "h" || name == "helpfull" || name == "?") {
      action = ArgsAction::kHelp;
      continue;
    }
    if (name == "version") {
      if (action == ArgsAction::kRun) action = ArgsAction::kVersion;
      continue;
    }
    absl::CommandLineFlag* flag = absl::FindCommandLineFlag(name);
    bool negated = false;
    if ((flag == nullptr || !IsClientFlag(*flag)) && absl::StartsWith(name, "no") && !has_value) {
      absl::CommandLineFlag* positive = absl::FindCommandLineFlag(name.substr(2));
      if (positive != nullptr && positive->IsOfType<bool>()) {
        flag = positive;
        negated = true;
      }
    }
    if (flag == nullptr || !IsClientFlag(*flag)) {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name));
    }
    if (!Applies(command, *flag)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", flag->Name(), " does not apply to '", command.name, "'"));
    }
    std::string flag_value = value;
    if (flag->IsOfType<bool>()) {
      if (!has_value) flag_value = negated ? "false" : "true";
    } else if (!has_value) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(
            absl::StrCat("--", name, " needs a value (--", name, "=VALUE)"));
      }
      flag_value = args[++i];
    }
    std::string error;
    if (!flag->ParseFrom(flag_value, &error)) {
      return absl::InvalidArgumentError(
          absl::StrCat("--", flag->Name(), ": bad value '", flag_value, "': ", error));
    }
  }
  return action;
}

int Main(int argc, char** argv) {
  // The engine parallelises inside Track() with its own pool; OpenCV's pool
  // on top would oversubscribe the cores and make timings noisy.
  cv::setNumThreads(1);
  FLAGS_logtostderr = true;
  google::InitGoogleLogging(argv[0]);
  google::InstallFailureSignalHandler();
  absl::SetProgramUsageMessage("vo_client <command> [--flag=value ...]; see vo_client --help");

  if (argc < 2) {
    std::cerr << GeneralHelp();
    return kExitUsage;
  }
  const std::string first = argv[1];
  if (first == "--help" || first == "-h" || first == "--helpfull" || first == "help") {
    if (first == "help" && argc >= 3) {
      if (const Command* command = FindCommand(argv[2])) {
        std::cout << CommandHelp(*command);
        return kExitOk;
      }
    }
    std::cout << GeneralHelp();
    return kExitOk;
  }
  if (first == "--version") {
    std::cout << VersionText();
    return kExitOk;
  }
  const Command* command = FindCommand(first);
  if (command == nullptr) {
    std::cerr << "vo_client: unknown command '" << first << "'\n"
              << "Run 'vo_client --help' for the commands.\n";
    return kExitUsage;
  }

  const std::vector<std::string> args(argv + 2, argv + argc);
  absl::StatusOr<ArgsAction> action = CheckArgs(*command, args);
  if (!action.ok()) return UsageError(command->name, action.status().message());
  if (*action == ArgsAction::kHelp) {
    std::cout << CommandHelp(*command);
    return kExitOk;
  }
  if (*action == ArgsAction::kVersion) {
    std::cout << VersionText();
    return kExitOk;
  }

  // Everything is known to parse: let absl set the flags (argv minus the
  // command).
  std::vector<char*> flag_argv;
  flag_argv.push_back(argv[0]);
  for (int i = 2; i < argc; ++i) flag_argv.push_back(argv[i]);
  absl::ParseCommandLine(static_cast<int>(flag_argv.size()), flag_argv.data());
  return command->run();
}

}  // namespace
}  // namespace vo::client

int main(int argc, char** argv) { return vo::client::Main(argc, argv); }
