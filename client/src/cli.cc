#include "cli.h"

#include <algorithm>
#include <opencv2/core.hpp>
#include <string>
#include <utility>
#include <vector>

#include "absl/flags/commandlineflag.h"
#include "absl/flags/parse.h"
#include "absl/flags/reflection.h"
#include "absl/status/statusor.h"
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

using FlagUses = std::vector<FlagUse>;

FlagUses Concat(std::initializer_list<FlagUses> groups) {
  FlagUses all;
  for (const FlagUses& group : groups) all.insert(all.end(), group.begin(), group.end());
  return all;
}

const FlagUses& EngineFlags() {
  static const auto* flags =
      new FlagUses{{"config"},   {"detector"},    {"depth"},
                   {"temporal"}, {"num_threads"}, {"max_features_per_bucket"}};
  return *flags;
}

// The server and how to reach it; every gRPC command takes them.
const FlagUses& ChannelFlags() {
  static const auto* flags =
      new FlagUses{{"server"}, {"tls_ca"}, {"tls_cert"}, {"tls_key"}, {"auth_token_file"}};
  return *flags;
}

// How stream and batch send frames.
const FlagUses& SendFlags() {
  static const auto* flags =
      new FlagUses{{"encoding"}, {"jpeg_quality"}, {"rate_hz"}, {"window"}, {"max_reconnects"}};
  return *flags;
}

Command RunEntry() {
  return {"run",
          "--sequence=DIR [flags]",
          "run the engine in process on a sequence; score it when ground truth exists",
          &CliRun,
          Concat({{{"sequence", true},
                   {"calib"},
                   {"camera"},
                   {"gt", false,
                    "ground-truth trajectory (KITTI or TUM); default DIR/poses.txt, or "
                    "dataset/poses/NN.txt for dataset/sequences/NN"},
                   {"lengths"},
                   {"output", false, "write the estimated trajectory here (see --format)"},
                   {"format"},
                   {"stats"},
                   {"plot"},
                   {"json", false,
                    "print one JSON object as the last stdout line: frames, lost_frames, "
                    "median_ms_per_frame, median_decode_ms, fps, and with ground truth "
                    "segments, t_err_pct, r_err_deg_per_m (null when segments == 0), "
                    "ate_rmse_m, ate_aligned_rmse_m, final_err_m"},
                   {"print_config"}},
                  EngineFlags()}),
          false,
          "A frame that cannot be used (corrupt or missing image, wrong size) stops the run "
          "with exit 1 and a message naming the file; no outputs are written then. Losing "
          "track is not an error: such frames are counted as lost_frames."};
}

Command EvalEntry() {
  return {"eval",
          "--gt=FILE --estimate=FILE [flags]",
          "score an estimated trajectory against ground truth (KITTI devkit metric, ATE)",
          &CliEval,
          {{"gt", true, "ground-truth trajectory (KITTI or TUM format)"},
           {"estimate", true},
           {"lengths"},
           {"json", false,
            "print one JSON object as the last stdout line: frames, segments, t_err_pct, "
            "r_err_deg_per_m (null when segments == 0), ate_rmse_m, ate_aligned_rmse_m, "
            "final_err_m"}}};
}

Command PlotEntry() {
  return {"plot",
          "--estimate=FILE --output=FILE.png [--gt=FILE]",
          "draw a trajectory (and its ground truth) as a PNG, top view with metre axes",
          &CliPlot,
          {{"estimate", true},
           {"gt", false, "ground-truth trajectory to draw beside it (adds an error panel)"},
           {"output", true, "PNG file to write"}}};
}

Command SynthEntry() {
  return {"synth",
          "--output=DIR [flags]",
          "render a synthetic stereo sequence with exact ground truth in KITTI layout",
          &CliSynth,
          {{"output", true, "folder to write the sequence to (created)"},
           {"frames"},
           {"seed"},
           {"trajectory"},
           {"frame_rate_hz"},
           {"vehicles"}}};
}

Command StreamEntry() {
  return {
      "stream",
      "--server=HOST:PORT --sequence=DIR [flags]",
      "stream a sequence to vo_server over gRPC and get poses back",
      &CliStream,
      Concat({{{"sequence"},
               {"calib"},
               {"camera"},
               {"gt"},
               {"lengths"},
               {"output"},
               {"format"},
               {"stats", false,
                "per-frame CSV, as run writes it; decode_ms and track_ms are the server's "
                "(decoding the frame, Track())"},
               {"plot"},
               {"json"}},
              EngineFlags(),
              ChannelFlags(),
              {{"rpc_timeout_s"}},
              SendFlags(),
              {{"preload"}, {"preload_max_mb"}, {"start_at_unix_s"}, {"label"}, {"keep_session"}}}),
      true};
}

Command WatchEntry() {
  return {"watch",
          "--server=HOST:PORT --session=ID",
          "follow a live session on vo_server",
          &CliWatch,
          Concat({{{"session", true},
                   {"from_frame"},
                   {"max_poses"},
                   {"output", false,
                    "write the watched poses here (see --format), also those received before a "
                    "watch that fails"},
                   {"format"},
                   {"stats", false,
                    "per-frame CSV of the watched poses, the columns of run --stats with the "
                    "server's decode and Track() times"},
                   {"json"}},
                  ChannelFlags(),
                  // One set of connection flags works for every gRPC command,
                  // so watch takes this one too.
                  {{"rpc_timeout_s", false,
                    "taken like the other gRPC commands take it, but unused: watch makes no "
                    "unary call"}}}),
          true};
}

Command SessionsEntry() {
  return {"sessions",
          "--server=HOST:PORT",
          "list the sessions of vo_server",
          &CliSessions,
          Concat({{{"json"}}, ChannelFlags(), {{"rpc_timeout_s"}}}),
          true};
}

Command BatchEntry() {
  return {"batch",
          "--servers=HOST:PORT,... --sequences=DIR,... --output_dir=DIR",
          "run many sequences over several vo_server instances, with failover",
          &CliBatch,
          Concat({{{"servers"},
                   {"sequences"},
                   {"root"},
                   {"output_dir", true},
                   {"camera"},
                   {"calib"},
                   {"gt", false,
                    "folder of ground-truth trajectories, DIR/<sequence folder name>.txt for "
                    "each sequence (KITTI or TUM); default: each sequence's own poses.txt, or "
                    "dataset/poses/NN.txt for dataset/sequences/NN",
                    "DIR"},
                   {"lengths"},
                   {"format"},
                   {"json"},
                   {"write_stats"},
                   {"parallel"},
                   {"max_attempts"},
                   {"server_wait_s"}},
                  EngineFlags(),
                  ChannelFlags(),
                  {{"rpc_timeout_s"}},
                  SendFlags()}),
          true};
}

Command HealthEntry() {
  return {"health",
          "--server=HOST:PORT",
          "check vo_server's health service; exit 0 only when SERVING",
          &CliHealth,
          Concat({ChannelFlags(), {{"rpc_timeout_s"}}}),
          true};
}

const std::vector<Command>& Commands() {
  static const auto* commands = new std::vector<Command>{
      RunEntry(),   EvalEntry(),     PlotEntry(),  SynthEntry(), StreamEntry(),
      WatchEntry(), SessionsEntry(), BatchEntry(), HealthEntry()};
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

const FlagUse* FindUse(const Command& command, absl::string_view name) {
  for (const FlagUse& use : command.flags) {
    if (name == use.name) return &use;
  }
  return nullptr;
}

// What the value of a flag looks like in the help ("--sequence=DIR").
std::string ValueName(const absl::CommandLineFlag& flag, const FlagUse* use) {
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
                                                           {"auth_token_file", "FILE"},
                                                           {"server", "HOST:PORT"},
                                                           {"servers", "HOST:PORT,..."},
                                                           {"sequences", "DIR,..."},
                                                           {"root", "DIR"},
                                                           {"output_dir", "DIR"},
                                                           {"session", "ID"}};
  if (flag.IsOfType<bool>()) return "";
  if (use != nullptr && use->value != nullptr) return absl::StrCat("=", use->value);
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
  return absl::StrCat("  --", flag.Name(), ValueName(flag, use), "\n", Wrap(help, 6));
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
      "(unknown command or flag, a flag that does not apply to the command, missing "
      "required flag, bad flag value). Progress and logs go to stderr, data to stdout.",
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
  for (const FlagUse& use : command.flags) {
    // Flags of the gRPC commands are not defined in a build without them.
    const absl::CommandLineFlag* flag = absl::FindCommandLineFlag(use.name);
    if (flag != nullptr) absl::StrAppend(&text, FlagLine(*flag, &use));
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
    if (FindUse(command, flag->Name()) == nullptr) {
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

// `text` printed by main, on stdout when exit_code is 0.
CommandLine Print(std::string text, int exit_code) {
  CommandLine line;
  line.text = std::move(text);
  line.exit_code = exit_code;
  return line;
}

}  // namespace

CommandLine ParseCommandLine(int argc, char** argv) {
  if (argc < 2) return Print(GeneralHelp(), kExitUsage);
  const std::string first = argv[1];
  if (first == "--help" || first == "-h" || first == "--helpfull" || first == "help") {
    if (first == "help" && argc >= 3) {
      if (const Command* command = FindCommand(argv[2])) {
        return Print(CommandHelp(*command), kExitOk);
      }
    }
    return Print(GeneralHelp(), kExitOk);
  }
  if (first == "--version") return Print(VersionText(), kExitOk);
  const Command* command = FindCommand(first);
  if (command == nullptr) {
    return Print(absl::StrCat("vo_client: unknown command '", first,
                              "'\nRun 'vo_client --help' for the commands.\n"),
                 kExitUsage);
  }

  const std::vector<std::string> args(argv + 2, argv + argc);
  absl::StatusOr<ArgsAction> action = CheckArgs(*command, args);
  if (action.ok() && *action == ArgsAction::kHelp) return Print(CommandHelp(*command), kExitOk);
  if (action.ok() && *action == ArgsAction::kVersion) return Print(VersionText(), kExitOk);
  CommandLine line;
  line.command = command;
  if (!action.ok()) {
    line.error = UsageError(action.status().message());
    return line;
  }
  // Everything is known to parse: let absl set the flags (argv minus the
  // command).
  std::vector<char*> flag_argv;
  flag_argv.push_back(argv[0]);
  for (int i = 2; i < argc; ++i) flag_argv.push_back(argv[i]);
  absl::ParseCommandLine(static_cast<int>(flag_argv.size()), flag_argv.data());
  return line;
}

}  // namespace vo::client
