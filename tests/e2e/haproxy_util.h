// HAProxy from Debian with the shipped deploy/haproxy/haproxy.cfg, its
// addresses set through the environment the config reads.
#ifndef VO_TESTS_E2E_HAPROXY_UTIL_H_
#define VO_TESTS_E2E_HAPROXY_UTIL_H_

#include <netinet/in.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "process_util.h"

namespace vo::e2e {

inline constexpr char kHaproxy[] = "/usr/sbin/haproxy";

inline bool HaveHaproxy() { return std::filesystem::exists(kHaproxy); }

// A loopback port free right now. HAProxy cannot bind port 0, so the test
// picks one; another process taking it in between fails the start loudly.
inline int FreeLoopbackPort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  ::close(fd);
  return port;
}

class HaproxyProcess {
 public:
  HaproxyProcess(const std::string& dir, const std::vector<std::string>& replicas)
      : port_(FreeLoopbackPort()), stats_port_(FreeLoopbackPort()) {
    ::setenv("VO_LB_BIND", absl::StrCat("127.0.0.1:", port_).c_str(), 1);
    ::setenv("VO_LB_STATS", absl::StrCat("127.0.0.1:", stats_port_).c_str(), 1);
    for (size_t i = 0; i < replicas.size(); ++i) {
      ::setenv(absl::StrCat("VO_REPLICA_", i + 1).c_str(), replicas[i].c_str(), 1);
    }
    // -db: stay in the foreground, so the test owns (and reaps) the process.
    process_ = std::make_unique<ChildProcess>(
        std::vector<std::string>{kHaproxy, "-db", "-f",
                                 VO_SOURCE_DIR "/deploy/haproxy/haproxy.cfg"},
        dir + "/haproxy.stdout", dir + "/haproxy.log");
  }

  int port() const { return port_; }
  std::string address() const { return absl::StrCat("127.0.0.1:", port_); }
  ChildProcess& process() { return *process_; }

 private:
  int port_;
  int stats_port_;
  std::unique_ptr<ChildProcess> process_;
};

}  // namespace vo::e2e

#endif  // VO_TESTS_E2E_HAPROXY_UTIL_H_
