#include "session_registry.h"

#include <sys/random.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <utility>

#include <glog/logging.h>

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

std::string ShortId(absl::string_view id) { return std::string(id.substr(0, 8)); }

}  // namespace

absl::StatusOr<std::string> GenerateSessionId() {
  unsigned char buf[kSessionIdBytes];
  if (!FillFromGetrandom(buf, sizeof(buf)) && !FillFromUrandom(buf, sizeof(buf))) {
    return absl::InternalError("no cryptographic random source (getrandom, /dev/urandom)");
  }
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(buf), sizeof(buf)));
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
    return absl::ResourceExhaustedError(absl::StrCat(
        "server holds ", sessions_.size(), " sessions, the limit (--max_sessions) is ",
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
      return absl::ResourceExhaustedError(absl::StrCat(
          "principal '", principal, "' holds ", owned,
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
    absl::StatusOr<std::string> id = GenerateSessionId();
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
  LOG(INFO) << "session " << ShortId(id) << " closed";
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
    LOG(INFO) << "session " << ShortId(s->id()) << " evicted after "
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
