#ifndef VO_SERVER_SRC_AUTH_H_
#define VO_SERVER_SRC_AUTH_H_

// Bearer-token authentication: the token table of --auth_tokens_file and the
// lookup of a call's `authorization` metadata in it.

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace vo::server {

// The one principal every call has when authentication is off: all sessions
// belong to it, so ownership checks always pass and behaviour is unchanged.
inline constexpr absl::string_view kAnonymousPrincipal = "";

// Shortest token accepted in a tokens file. 16 printable characters are far
// beyond guessing over the network; shorter ones are almost always a
// placeholder someone forgot to replace.
inline constexpr size_t kMinTokenLength = 16;

// principal -> token pairs. Only SHA-256 digests of the tokens are kept, so
// the table never holds a token a crash dump could leak, and every digest
// has the same length, so a lookup leaks neither which token nor how long.
//
// Immutable after Parse(); thread-safe.
class TokenTable {
 public:
  // One `principal token` pair per line, separated by spaces or tabs; blank
  // lines and lines starting with '#' are ignored. A principal may have
  // several tokens (rotation); a token may not appear twice. InvalidArgument
  // naming the (1-based) line for anything else; the message never contains
  // the token.
  static absl::StatusOr<TokenTable> Parse(absl::string_view text);
  // Parse() of a file; InvalidArgument when it cannot be read.
  static absl::StatusOr<TokenTable> LoadFile(const std::string& path);

  // The principal for the value of an `authorization` header
  // ("Bearer <token>", scheme case-insensitive). UNAUTHENTICATED for a
  // missing scheme or an unknown token. Takes the same time for every token
  // of a given length: every entry is compared, without early exit.
  absl::StatusOr<std::string> Authenticate(absl::string_view authorization) const;

  size_t size() const { return entries_.size(); }

 private:
  using Digest = std::array<uint8_t, 32>;
  struct Entry {
    std::string principal;
    Digest digest;
  };

  static Digest Sha256(absl::string_view text);

  std::vector<Entry> entries_;
};

}  // namespace vo::server

#endif  // VO_SERVER_SRC_AUTH_H_
