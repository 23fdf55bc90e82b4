#include "session_lease.h"

#include <dirent.h>
#include <fcntl.h>
#include <glog/logging.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace vo::server {
namespace {

constexpr char kLeasePrefix[] = "lease.";
constexpr char kLeaseMagic[] = "vo-lease";

absl::Status ErrnoStatus(absl::string_view what, const std::string& path) {
  return absl::InternalError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
}

absl::StatusOr<std::string> ReadSmallFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", path));
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// A temporary name no other process uses: the link source must be ours.
std::string TempName(const std::string& dir, const std::string& owner) {
  static std::atomic<uint64_t> counter{0};
  return absl::StrCat(dir, "/.lease-", std::hash<std::string>()(owner), "-", ::getpid(), "-",
                      counter.fetch_add(1));
}

}  // namespace

std::string EncodeLease(const LeaseRecord& lease) {
  return absl::StrCat(kLeaseMagic, " 1 ", lease.owner, " ", absl::ToUnixMillis(lease.expiry), "\n");
}

absl::StatusOr<LeaseRecord> DecodeLease(const std::string& text, const std::string& path) {
  const std::vector<std::string> fields =
      absl::StrSplit(absl::StripTrailingAsciiWhitespace(text), ' ');
  int64_t expiry_ms = 0;
  if (fields.size() != 4 || fields[0] != kLeaseMagic || fields[1] != "1" || fields[2].empty() ||
      !absl::SimpleAtoi(fields[3], &expiry_ms)) {
    return absl::DataLossError(absl::StrCat("lease file ", path, " is corrupt (expected '",
                                            kLeaseMagic, " 1 OWNER EXPIRY_UNIX_MS', got ",
                                            text.size(),
                                            " bytes): remove it once no replica runs "
                                            "the session"));
  }
  return LeaseRecord{fields[2], absl::FromUnixMillis(expiry_ms)};
}

std::string LeasePath(const std::string& dir, int64_t generation) {
  return absl::StrCat(dir, "/", kLeasePrefix, generation);
}

int64_t LatestLeaseGeneration(const std::string& dir) {
  int64_t latest = 0;
  if (DIR* d = ::opendir(dir.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      absl::string_view name(e->d_name);
      int64_t generation = 0;
      if (absl::ConsumePrefix(&name, kLeasePrefix) && absl::SimpleAtoi(name, &generation)) {
        latest = std::max(latest, generation);
      }
    }
    ::closedir(d);
  }
  return latest;
}

std::string DefaultLeaseOwner() {
  char host[256] = {};
  if (::gethostname(host, sizeof(host) - 1) != 0) std::strcpy(host, "host");
  std::random_device random;
  return absl::StrCat(host, "-", ::getpid(), "-", absl::Hex(random(), absl::kZeroPad8));
}

SessionLeases::SessionLeases(SessionLeasesOptions options) : options_(std::move(options)) {
  renewer_ = std::thread([this] { RenewLoop(); });
}

SessionLeases::~SessionLeases() { StopRenewing(); }

void SessionLeases::StopRenewing() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (renewer_.joinable() && renewer_.get_id() != std::this_thread::get_id()) renewer_.join();
}

absl::Status SessionLeases::WriteLease(const std::string& dir, int64_t generation,
                                       const LeaseRecord& record, bool create) const {
  const std::string temp = TempName(dir, options_.owner);
  const std::string text = EncodeLease(record);
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) return ErrnoStatus("cannot create", temp);
  const bool written = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::close(fd);
  const std::string path = LeasePath(dir, generation);
  absl::Status status;
  if (!written) {
    status = ErrnoStatus("cannot write", temp);
  } else if (create) {
    if (::link(temp.c_str(), path.c_str()) != 0) {
      status = errno == EEXIST
                   ? absl::UnavailableError(absl::StrCat("another replica took ", path, " first"))
                   : ErrnoStatus("cannot create", path);
    }
  } else if (::rename(temp.c_str(), path.c_str()) != 0) {
    status = ErrnoStatus("cannot replace", path);
  }
  ::unlink(temp.c_str());
  return status;
}

absl::Status SessionLeases::Acquire(const std::string& id, const std::string& session_dir) {
  const absl::Time now = options_.clock();
  const int64_t latest = LatestLeaseGeneration(session_dir);
  if (latest > 0) {
    const std::string path = LeasePath(session_dir, latest);
    absl::StatusOr<std::string> text = ReadSmallFile(path);
    if (!text.ok()) return absl::UnavailableError(text.status().message());  // superseded
    absl::StatusOr<LeaseRecord> current = DecodeLease(*text, path);
    if (!current.ok()) return current.status();
    if (current->owner != options_.owner && current->expiry > now) {
      return absl::UnavailableError(absl::StrCat(
          "session is leased to replica ", current->owner, " for another ",
          absl::FormatDuration(absl::Ceil(current->expiry - now, absl::Milliseconds(1))),
          "; retry after that"));
    }
  }
  // A new generation even over our own lease: a copy of this process from
  // before a restart may be the one that wrote it.
  const LeaseRecord mine{options_.owner, now + options_.ttl};
  if (absl::Status s = WriteLease(session_dir, latest + 1, mine, /*create=*/true); !s.ok()) {
    return s;
  }
  for (int64_t g = 1; g <= latest; ++g) ::unlink(LeasePath(session_dir, g).c_str());
  std::lock_guard<std::mutex> lock(mu_);
  held_[id] = Held{session_dir, latest + 1, mine.expiry};
  return absl::OkStatus();
}

bool SessionLeases::Holds(const std::string& id) const {
  std::lock_guard<std::mutex> lock(mu_);
  const auto it = held_.find(id);
  return it != held_.end() && options_.clock() < it->second.expiry - options_.ttl / 4;
}

void SessionLeases::Release(const std::string& id) {
  Held held;
  {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = held_.find(id);
    if (it == held_.end()) return;
    held = it->second;
    held_.erase(it);
  }
  if (LatestLeaseGeneration(held.dir) != held.generation) return;  // already taken
  const LeaseRecord released{options_.owner, absl::UnixEpoch()};
  if (absl::Status s = WriteLease(held.dir, held.generation, released, /*create=*/false); !s.ok()) {
    LOG(WARNING) << "lease not released (it runs out by itself): " << s;
  }
}

void SessionLeases::Forget(const std::string& id) {
  std::lock_guard<std::mutex> lock(mu_);
  held_.erase(id);
}

void SessionLeases::ReleaseAll() {
  std::vector<std::string> ids;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, held] : held_) ids.push_back(id);
  }
  for (const std::string& id : ids) Release(id);
  LOG(INFO) << "released " << ids.size() << " session lease(s)";
}

std::vector<std::string> SessionLeases::RenewAll() {
  std::map<std::string, Held> held;
  {
    std::lock_guard<std::mutex> lock(mu_);
    held = held_;
  }
  std::vector<std::string> lost;
  for (auto& [id, lease] : held) {
    const absl::Time now = options_.clock();
    // Past its expiry another replica may already run it: never extend.
    bool ok = now < lease.expiry && LatestLeaseGeneration(lease.dir) == lease.generation;
    const LeaseRecord renewed{options_.owner, now + options_.ttl};
    if (ok) ok = WriteLease(lease.dir, lease.generation, renewed, /*create=*/false).ok();
    // A taker that read the old expiry before our rename created a later
    // generation: it wins.
    if (ok) ok = LatestLeaseGeneration(lease.dir) == lease.generation;
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = held_.find(id);
    if (it == held_.end() || it->second.generation != lease.generation) continue;
    if (ok) {
      it->second.expiry = renewed.expiry;
    } else {
      held_.erase(it);
      lost.push_back(id);
    }
  }
  if (!lost.empty()) {
    LOG(WARNING) << lost.size() << " session lease(s) lost to another replica";
    if (options_.on_lost) options_.on_lost(lost);
  }
  return lost;
}

int SessionLeases::num_held() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(held_.size());
}

void SessionLeases::RenewLoop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stop_) {
    cv_.wait_for(lock, absl::ToChronoMilliseconds(options_.ttl / 4));
    if (stop_) break;
    lock.unlock();
    RenewAll();
    lock.lock();
  }
}

}  // namespace vo::server
