#ifndef VO_SERVER_SRC_SESSION_REGISTRY_H_
#define VO_SERVER_SRC_SESSION_REGISTRY_H_

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "metrics.h"
#include "session.h"
#include "types.h"

namespace vo::server {

struct SessionRegistryOptions {
  // Sessions held at once; CreateSession beyond it is RESOURCE_EXHAUSTED.
  int max_sessions = 32;
  // A session with no open Track stream and no frame for this long is
  // evicted (closed and dropped), so a robot that vanished does not hold an
  // engine forever. Long enough to ride out a Wi-Fi drop and resume.
  absl::Duration idle_timeout = absl::Seconds(300);
  // Sessions one principal (SessionConfig::principal) may hold at once, so
  // one client cannot take every slot; 0 = no per-principal limit.
  int max_sessions_per_principal = 0;
};

// 128 bits from the kernel's CSPRNG (getrandom(2), falling back to
// /dev/urandom) as 32 lowercase hex digits. Internal if neither works.
absl::StatusOr<std::string> GenerateSessionId();

// Session id -> Session. Enforces the session limit and evicts idle sessions;
// refuses new sessions once draining. Thread-safe; its lock is never held
// while calling into a session that may call back.
class SessionRegistry {
 public:
  SessionRegistry(SessionRegistryOptions options, Metrics* metrics, Clock clock);

  const SessionRegistryOptions& options() const { return options_; }

  // Quick check before building an engine: UNAVAILABLE when draining,
  // RESOURCE_EXHAUSTED when full or when `principal` holds its limit.
  // Insert() checks again.
  absl::Status CheckCapacity(absl::string_view principal = {}) const;
  // A fresh id that no live session uses.
  absl::StatusOr<std::string> NewSessionId() const;
  absl::Status Insert(std::shared_ptr<Session> session);

  // NOT_FOUND for an unknown (closed, evicted) id.
  absl::StatusOr<std::shared_ptr<Session>> Get(absl::string_view id) const;
  // Drops the session and closes it; NOT_FOUND when unknown.
  absl::StatusOr<std::shared_ptr<Session>> Remove(absl::string_view id);
  // Every session, oldest first.
  std::vector<std::shared_ptr<Session>> List() const;
  // The sessions of one principal, oldest first.
  std::vector<std::shared_ptr<Session>> ListOwnedBy(absl::string_view principal) const;

  // Closes and drops every idle session; returns how many.
  int EvictIdle(absl::Time now);

  void StartDraining();
  bool draining() const;
  size_t size() const;

 private:
  struct Entry {
    std::shared_ptr<Session> session;
    uint64_t sequence = 0;  // insertion order, for List()
  };

  absl::Status CheckCapacityLocked(absl::string_view principal) const;

  const SessionRegistryOptions options_;
  Metrics* const metrics_;
  const Clock clock_;

  mutable std::mutex mu_;
  std::unordered_map<std::string, Entry> sessions_;
  uint64_t next_sequence_ = 0;
  bool draining_ = false;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_SESSION_REGISTRY_H_
