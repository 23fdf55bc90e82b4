#include "session_registry.h"

#include <glog/logging.h>
#include <openssl/sha.h>
#include <sys/random.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"

namespace vo::server {
namespace {

constexpr size_t kSessionIdBytes = 16;  // 128 bits

bool FillFromGetrandom(unsigned char* buf, size_t n) {
  size_t done = 0;
  while (done < n) {
    const ssize_t got = getrandom(buf + done, n - done, 0);
    if (got < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    done += static_cast<size_t>(got);
  }
  return true;
}

bool FillFromUrandom(unsigned char* buf, size_t n) {
  FILE* f = std::fopen("/dev/urandom", "rb");
  if (f == nullptr) return false;
  const size_t got = std::fread(buf, 1, n, f);
  std::fclose(f);
  return got == n;
}

bool IsLowerHex(absl::string_view s) {
  for (char c : s) {
    if (!absl::ascii_isxdigit(c) || absl::ascii_isupper(c)) return false;
  }
  return true;
}

// gRPC metadata values (x-vo-owner) are printable ASCII without spaces.
bool IsPrintableAddress(absl::string_view s) {
  if (s.empty()) return false;
  for (char c : s) {
    if (c < 0x21 || c > 0x7e) return false;
  }
  return true;
}

}  // namespace

std::string ReplicaTag(absl::string_view address) {
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(address.data()), address.size(), digest);
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(digest), kReplicaTagLength / 2));
}

absl::StatusOr<std::string> GenerateSessionId(absl::string_view replica_tag) {
  if (!replica_tag.empty() &&
      (replica_tag.size() != kReplicaTagLength || !IsLowerHex(replica_tag))) {
    return absl::InvalidArgumentError(absl::StrCat("replica tag '", replica_tag, "' is not ",
                                                   kReplicaTagLength, " lowercase hex digits"));
  }
  unsigned char buf[kSessionIdBytes];
  if (!FillFromGetrandom(buf, sizeof(buf)) && !FillFromUrandom(buf, sizeof(buf))) {
    return absl::InternalError("no cryptographic random source (getrandom, /dev/urandom)");
  }
  std::string random =
      absl::BytesToHexString(absl::string_view(reinterpret_cast<const char*>(buf), sizeof(buf)));
  if (replica_tag.empty()) return random;
  return absl::StrCat(replica_tag, "-", random);
}

absl::string_view SessionIdReplicaTag(absl::string_view id) {
  if (id.size() != kReplicaTagLength + 1 + kRandomSessionIdLength || id[kReplicaTagLength] != '-') {
    return {};
  }
  const absl::string_view tag = id.substr(0, kReplicaTagLength);
  if (!IsLowerHex(tag) || !IsLowerHex(id.substr(kReplicaTagLength + 1))) return {};
  return tag;
}

absl::StatusOr<ReplicaMap> ReplicaMap::Create(const std::string& self,
                                              const std::vector<std::string>& peers) {
  ReplicaMap map;
  if (self.empty()) {
    if (!peers.empty()) {
      return absl::InvalidArgumentError(
          "peer_addresses needs advertise_address (the address this replica is reached at)");
    }
    return map;
  }
  std::vector<std::string> all = peers;
  all.push_back(self);
  for (const std::string& address : all) {
    if (!IsPrintableAddress(address)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "replica address '", address, "' is empty or not printable ASCII without spaces"));
    }
    const std::string tag = ReplicaTag(address);
    auto [it, inserted] = map.address_by_tag_.emplace(tag, address);
    if (!inserted && it->second != address) {
      return absl::InvalidArgumentError(absl::StrCat("replica addresses '", it->second, "' and '",
                                                     address, "' share the tag ", tag,
                                                     "; session ids could not tell them apart"));
    }
  }
  map.self_address_ = self;
  map.self_tag_ = ReplicaTag(self);
  return map;
}

ReplicaMap::Owner ReplicaMap::OwnerOf(absl::string_view session_id) const {
  Owner owner;
  owner.tag = std::string(SessionIdReplicaTag(session_id));
  if (owner.tag.empty() || owner.tag == self_tag_) return owner;  // kSelf
  auto it = address_by_tag_.find(owner.tag);
  if (it == address_by_tag_.end()) {
    owner.kind = Owner::Kind::kUnknownTag;
  } else {
    owner.kind = Owner::Kind::kPeer;
    owner.address = it->second;
  }
  return owner;
}

SessionRegistry::SessionRegistry(SessionRegistryOptions options, Metrics* metrics, Clock clock)
    : options_(std::move(options)), metrics_(metrics), clock_(std::move(clock)) {}

absl::Status SessionRegistry::CheckCapacity(absl::string_view principal) const {
  std::lock_guard<std::mutex> lock(mu_);
  return CheckCapacityLocked(principal);
}

absl::Status SessionRegistry::CheckCapacityLocked(absl::string_view principal) const {
  if (draining_) {
    return absl::UnavailableError("server is shutting down; no new sessions");
  }
  if (static_cast<int>(sessions_.size()) >= options_.max_sessions) {
    return absl::ResourceExhaustedError(
        absl::StrCat("server holds ", sessions_.size(), " sessions, the limit (--max_sessions) is ",
                     options_.max_sessions, "; close a session or retry later"));
  }
  if (options_.max_sessions_per_principal > 0) {
    // A few dozen sessions at most: counting beats keeping a second index
    // in step with every insert, remove and eviction.
    int owned = 0;
    for (const auto& [id, entry] : sessions_) {
      if (entry.session->config().principal == principal) ++owned;
    }
    if (owned >= options_.max_sessions_per_principal) {
      return absl::ResourceExhaustedError(
          absl::StrCat("principal '", principal, "' holds ", owned,
                       " sessions, the limit (--max_sessions_per_principal) is ",
                       options_.max_sessions_per_principal, "; close one of them first"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> SessionRegistry::NewSessionId() const {
  // A collision among 2^128 ids is not going to happen; the check costs
  // nothing and makes uniqueness a fact rather than a probability.
  for (;;) {
    absl::StatusOr<std::string> id = GenerateSessionId(options_.replica_tag);
    if (!id.ok()) return id;
    std::lock_guard<std::mutex> lock(mu_);
    if (sessions_.count(*id) == 0) return id;
  }
}

absl::Status SessionRegistry::Insert(std::shared_ptr<Session> session) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (absl::Status s = CheckCapacityLocked(session->config().principal); !s.ok()) return s;
    if (sessions_.count(session->id()) != 0) {
      return absl::InternalError("session id collision");
    }
    const std::string id = session->id();
    sessions_[id] = Entry{std::move(session), next_sequence_++};
  }
  metrics_->SessionCreated();
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Get(absl::string_view id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = sessions_.find(std::string(id));
  if (it == sessions_.end()) {
    return absl::NotFoundError(absl::StrCat(
        "unknown session id '", id, "' (never created, closed, or evicted after being idle)"));
  }
  return it->second.session;
}

absl::StatusOr<std::shared_ptr<Session>> SessionRegistry::Remove(absl::string_view id) {
  std::shared_ptr<Session> session;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = sessions_.find(std::string(id));
    if (it == sessions_.end()) {
      return absl::NotFoundError(absl::StrCat("unknown session id '", id, "'"));
    }
    session = std::move(it->second.session);
    sessions_.erase(it);
  }
  session->Close();
  metrics_->SessionEnded(SessionEndReason::kClosed);
  LOG(INFO) << "session " << ShortSessionId(id) << " closed";
  return session;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::List() const {
  std::vector<const Entry*> entries;
  std::vector<std::shared_ptr<Session>> out;
  std::lock_guard<std::mutex> lock(mu_);
  entries.reserve(sessions_.size());
  for (const auto& [id, entry] : sessions_) entries.push_back(&entry);
  std::sort(entries.begin(), entries.end(),
            [](const Entry* a, const Entry* b) { return a->sequence < b->sequence; });
  out.reserve(entries.size());
  for (const Entry* e : entries) out.push_back(e->session);
  return out;
}

std::vector<std::shared_ptr<Session>> SessionRegistry::ListOwnedBy(
    absl::string_view principal) const {
  std::vector<std::shared_ptr<Session>> out;
  for (std::shared_ptr<Session>& s : List()) {
    if (s->config().principal == principal) out.push_back(std::move(s));
  }
  return out;
}

int SessionRegistry::EvictIdle(absl::Time now) {
  std::vector<std::shared_ptr<Session>> evicted;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (it->second.session->IsIdle(now, options_.idle_timeout)) {
        evicted.push_back(std::move(it->second.session));
        it = sessions_.erase(it);
      } else {
        ++it;
      }
    }
  }
  // Closing wakes watchers; do it without the registry lock.
  for (const std::shared_ptr<Session>& s : evicted) {
    s->Close();
    metrics_->SessionEnded(SessionEndReason::kEvicted);
    LOG(INFO) << "session " << ShortSessionId(s->id()) << " evicted after "
              << absl::FormatDuration(options_.idle_timeout) << " idle";
  }
  return static_cast<int>(evicted.size());
}

void SessionRegistry::StartDraining() {
  std::lock_guard<std::mutex> lock(mu_);
  draining_ = true;
}

bool SessionRegistry::draining() const {
  std::lock_guard<std::mutex> lock(mu_);
  return draining_;
}

size_t SessionRegistry::size() const {
  std::lock_guard<std::mutex> lock(mu_);
  return sessions_.size();
}

}  // namespace vo::server
