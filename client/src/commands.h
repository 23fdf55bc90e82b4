#ifndef VO_CLIENT_SRC_COMMANDS_H_
#define VO_CLIENT_SRC_COMMANDS_H_

// The vo_client subcommands. main.cc parses flags (absl) and dispatches on the
// first positional argument; each Run*Command returns the process exit code:
// 0 ok, 1 failure, 2 usage error.

namespace vo::client {

int RunRunCommand();    // in-process engine on a KITTI-layout sequence
int RunEvalCommand();   // score an estimate against ground truth
int RunPlotCommand();   // draw a trajectory PNG
int RunSynthCommand();  // write a synthetic sequence

// gRPC commands (built when the service is built).
int RunStreamCommand();
int RunWatchCommand();
int RunSessionsCommand();
int RunHealthCommand();
int RunBatchCommand();  // many sequences over several servers

}  // namespace vo::client

#endif  // VO_CLIENT_SRC_COMMANDS_H_
