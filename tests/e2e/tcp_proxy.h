#ifndef VO_TESTS_E2E_TCP_PROXY_H_
#define VO_TESTS_E2E_TCP_PROXY_H_

// A loopback TCP forwarder the tests can cut: SeverAll() closes every open
// connection on both sides at once, the way a dropped link (or a restarted
// NAT box) ends a client's gRPC connection. New connections keep working.

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace vo::e2e {

class TcpProxy {
 public:
  explicit TcpProxy(int target_port) : target_port_(target_port) {
    listen_fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    const int one = 1;
    setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    EXPECT_EQ(bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
    EXPECT_EQ(listen(listen_fd_, 16), 0);
    socklen_t len = sizeof(addr);
    getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len);
    port_ = ntohs(addr.sin_port);
    EXPECT_EQ(pipe(wake_), 0);
    accept_thread_ = std::thread([this] { AcceptLoop(); });
  }

  ~TcpProxy() {
    stopping_ = true;
    const char c = 'x';
    (void)!write(wake_[1], &c, 1);
    accept_thread_.join();
    SeverAll();
    std::vector<std::thread> pumps;
    {
      std::lock_guard<std::mutex> lock(mu_);
      pumps.swap(pumps_);
    }
    for (std::thread& t : pumps) t.join();
    for (const Connection& c : connections_) {
      close(c.client_fd);
      close(c.server_fd);
    }
    close(listen_fd_);
    close(wake_[0]);
    close(wake_[1]);
  }

  int port() const { return port_; }
  int connections_accepted() const { return accepted_.load(); }

  void SeverAll() {
    std::lock_guard<std::mutex> lock(mu_);
    for (Connection& c : connections_) {
      if (c.open) {
        shutdown(c.client_fd, SHUT_RDWR);
        shutdown(c.server_fd, SHUT_RDWR);
        c.open = false;
      }
    }
  }

 private:
  struct Connection {
    int client_fd;
    int server_fd;
    bool open;
  };

  void AcceptLoop() {
    for (;;) {
      pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
      if (poll(fds, 2, -1) < 0) continue;
      if (stopping_ || (fds[1].revents & POLLIN)) return;
      if (!(fds[0].revents & POLLIN)) continue;
      const int client = accept(listen_fd_, nullptr, nullptr);
      if (client < 0) continue;
      const int server = socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in addr{};
      addr.sin_family = AF_INET;
      addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      addr.sin_port = htons(static_cast<uint16_t>(target_port_));
      if (connect(server, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
        close(client);
        close(server);
        continue;
      }
      ++accepted_;
      std::lock_guard<std::mutex> lock(mu_);
      connections_.push_back({client, server, true});
      pumps_.emplace_back([client, server] { Pump(client, server); });
    }
  }

  // Copies both ways until either side ends, then shuts both down. The fds
  // are closed only in the destructor, so SeverAll never touches a number
  // the process has reused.
  static void Pump(int a, int b) {
    char buffer[1 << 16];
    for (;;) {
      pollfd fds[2] = {{a, POLLIN, 0}, {b, POLLIN, 0}};
      if (poll(fds, 2, -1) < 0) break;
      bool done = false;
      for (int i = 0; i < 2 && !done; ++i) {
        if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        const ssize_t n = read(fds[i].fd, buffer, sizeof(buffer));
        if (n <= 0) {
          done = true;
          break;
        }
        const int out = i == 0 ? b : a;
        for (ssize_t sent = 0; sent < n;) {
          // MSG_NOSIGNAL: the peer the test just cut off must not kill the
          // test process with SIGPIPE.
          const ssize_t w = send(out, buffer + sent, static_cast<size_t>(n - sent), MSG_NOSIGNAL);
          if (w <= 0) {
            done = true;
            break;
          }
          sent += w;
        }
      }
      if (done) break;
    }
    shutdown(a, SHUT_RDWR);
    shutdown(b, SHUT_RDWR);
  }

  const int target_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  int wake_[2] = {-1, -1};
  std::atomic<bool> stopping_{false};
  std::atomic<int> accepted_{0};
  std::thread accept_thread_;
  std::mutex mu_;
  std::vector<Connection> connections_;
  std::vector<std::thread> pumps_;
};

}  // namespace vo::e2e

#endif  // VO_TESTS_E2E_TCP_PROXY_H_
