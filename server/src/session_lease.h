#ifndef VO_SERVER_SRC_SESSION_LEASE_H_
#define VO_SERVER_SRC_SESSION_LEASE_H_

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "types.h"

namespace vo::server {

// Who runs a session, when replicas share one --checkpoint_dir: a lease in
// the session's folder, `lease.<generation>`, one text line naming the owner
// and the wall-clock time the lease runs out.
//
// Only plain file operations, so it works on any shared file system that
// has atomic rename and link (NFS included) and no lock is held across the
// network:
//  - taking a session (new, or one whose lease ran out) creates the next
//    generation's file with link(2) from a complete temporary file: link
//    fails when the name exists, so of two replicas racing for one
//    generation exactly one wins, and readers never see half a file;
//  - the owner renews by renaming a fresh copy over its own generation, and
//    counts the lease lost as soon as a later generation exists;
//  - the owner stops writing the session well before the expiry it wrote
//    (`Holds`), and a taker waits for that expiry, so the two never write at
//    once while their clocks agree to within that margin.
// A released lease (drain) keeps its file with expiry 0: taken at once.
struct LeaseRecord {
  std::string owner;
  absl::Time expiry;
};

// "vo-lease 1 <owner> <expiry in unix ms>\n".
std::string EncodeLease(const LeaseRecord& lease);
// DataLoss naming `path` for anything that is not a lease line.
absl::StatusOr<LeaseRecord> DecodeLease(const std::string& text, const std::string& path);

struct SessionLeasesOptions {
  // This replica, as written into its leases: unique among live replicas.
  std::string owner;
  // How long a lease lasts without renewal: the time a killed replica's
  // sessions wait before another replica takes them over.
  absl::Duration ttl = absl::Seconds(2);
  Clock clock = [] { return absl::Now(); };
  // Called from the renewal thread with the sessions whose lease another
  // replica took: they must stop here.
  std::function<void(const std::vector<std::string>& ids)> on_lost;
};

// The leases this replica holds, and the thread that renews them.
// Thread-safe.
class SessionLeases {
 public:
  explicit SessionLeases(SessionLeasesOptions options);
  ~SessionLeases();  // stops renewing; leaves the leases to run out

  // Takes the lease of the session in `session_dir` (created if it has
  // none). OK when this replica holds it afterwards; UNAVAILABLE naming the
  // owner and its expiry when a live replica holds it or won the race;
  // DATA_LOSS for a corrupt lease file; INTERNAL for a failed file call.
  absl::Status Acquire(const std::string& id, const std::string& session_dir);
  // True while this replica may write the session: held, and not within a
  // quarter of the ttl of its expiry (a late renewal stops writes first).
  bool Holds(const std::string& id) const;
  // Gives the lease up (expiry 0): another replica may take it at once.
  void Release(const std::string& id);
  // Forgets the lease without touching the file (the folder is gone).
  void Forget(const std::string& id);
  void ReleaseAll();
  // Joins the renewal thread (drain: before ReleaseAll, so no renewal
  // rewrites a released lease). Idempotent.
  void StopRenewing();
  // One renewal pass; the thread calls it every ttl / 4. Returns the ids
  // lost to another replica (also passed to on_lost).
  std::vector<std::string> RenewAll();
  int num_held() const;
  const std::string& owner() const { return options_.owner; }
  absl::Duration ttl() const { return options_.ttl; }

 private:
  struct Held {
    std::string dir;
    int64_t generation = 0;
    absl::Time expiry;
  };
  // Writes `record` as `dir`/lease.<generation>: by link (fails if it exists)
  // or by rename over it.
  absl::Status WriteLease(const std::string& dir, int64_t generation, const LeaseRecord& record,
                          bool create) const;
  void RenewLoop();

  const SessionLeasesOptions options_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ = false;
  std::map<std::string, Held> held_;
  std::thread renewer_;
};

// A default owner id for this process: host, pid and random bits, so two
// processes never share one, even on one host.
std::string DefaultLeaseOwner();

// The highest lease generation in `dir` (0: none) and its file name.
int64_t LatestLeaseGeneration(const std::string& dir);
std::string LeasePath(const std::string& dir, int64_t generation);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_SESSION_LEASE_H_
