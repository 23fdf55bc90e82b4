#ifndef VO_CLIENT_SRC_CLI_H_
#define VO_CLIENT_SRC_CLI_H_

// The command line of vo_client: the command table, help texts and the check
// that every flag exists, applies to the command and has a parseable value.

#include <string>
#include <vector>

#include "absl/status/status.h"

namespace vo::client {

// One flag of one command.
struct FlagUse {
  const char* name;
  bool required = false;
  // Replace the flag's generic help and value name ("=FILE") for this
  // command when set.
  const char* help = nullptr;
  const char* value = nullptr;
};

struct Command {
  const char* name;
  const char* synopsis;
  const char* summary;
  // Reads the command's flags into its options and runs it (commands.h).
  absl::Status (*run)();
  // Every flag the command takes; any other is a usage error.
  std::vector<FlagUse> flags;
  bool grpc = false;
  const char* notes = nullptr;
};

// What main does with one command line: run `command` (its flags are set),
// or print `text` and exit with `exit_code` (help, version, no command or
// an unknown one: text then goes to stderr).
struct CommandLine {
  const Command* command = nullptr;
  // A usage error of the command's flags (IsUsageError); `command` is set.
  absl::Status error;
  std::string text;
  int exit_code = 0;
};

// Parses argv. Checks every flag before absl::ParseCommandLine sees it, so
// that a bad flag is a usage error (exit 2) rather than absl's exit 1, and a
// flag the command does not take is refused rather than ignored.
CommandLine ParseCommandLine(int argc, char** argv);

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_CLI_H_
