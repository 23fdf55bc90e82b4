#ifndef VO_SERVER_SRC_SESSION_REGISTRY_H_
#define VO_SERVER_SRC_SESSION_REGISTRY_H_

#include <cstdint>
#include <map>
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
  // ReplicaTag(--advertise_address), or empty for a single replica: new
  // session ids carry it (see GenerateSessionId).
  std::string replica_tag = std::string();
};

// Session ids and replica tags.
//
// A session id is 128 bits from the kernel's CSPRNG (getrandom(2), falling
// back to /dev/urandom) as 32 lowercase hex digits. With several replicas
// behind one address (vo_server --advertise_address) it is prefixed with the
// owning replica's tag: "<8 hex tag>-<32 hex>", 41 characters of [0-9a-f-],
// safe in URLs, paths and metadata. The tag is routing information, not a
// secret (every session of a replica shares it); the 128 random bits remain
// the session's access token.
inline constexpr size_t kReplicaTagLength = 8;
inline constexpr size_t kRandomSessionIdLength = 32;

// The tag of the replica that advertises `address` (HOST:PORT as given, no
// normalisation): the first 8 hex digits of SHA-256(address), i.e.
// `printf %s HOST:PORT | sha256sum | cut -c1-8`, so a proxy or a script can
// compute it too.
std::string ReplicaTag(absl::string_view address);

// `replica_tag` empty: 32 hex digits; else "<replica_tag>-<32 hex digits>"
// (InvalidArgument unless the tag is 8 lowercase hex digits). Internal if no
// random source works.
absl::StatusOr<std::string> GenerateSessionId(absl::string_view replica_tag = {});

// The replica tag of a well-formed tagged id; empty for an untagged id and
// for anything that is not a session id at all.
absl::string_view SessionIdReplicaTag(absl::string_view id);

// Which replica owns a session id. Built once from vo_server's
// --advertise_address and --peer_addresses; immutable, so thread-safe.
class ReplicaMap {
 public:
  // Single replica: owns every id.
  ReplicaMap() = default;
  // `self` may be empty (single replica; then `peers` must be too). `peers`
  // may list `self`. InvalidArgument for an empty or non-printable address,
  // or two different addresses with the same tag (rename one: the tag is
  // all a session id says about its owner).
  static absl::StatusOr<ReplicaMap> Create(const std::string& self,
                                           const std::vector<std::string>& peers);

  const std::string& self_address() const { return self_address_; }
  const std::string& self_tag() const { return self_tag_; }

  struct Owner {
    enum class Kind {
      kSelf,        // untagged, or this replica's tag: the local registry decides
      kPeer,        // another known replica: `address`
      kUnknownTag,  // tagged, but no known replica has the tag
    };
    Kind kind = Kind::kSelf;
    std::string tag;
    std::string address;
  };
  Owner OwnerOf(absl::string_view session_id) const;

 private:
  std::string self_address_;
  std::string self_tag_;
  std::map<std::string, std::string> address_by_tag_;  // peers, self included
};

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
  // A fresh id that no live session uses, tagged with options().replica_tag.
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
