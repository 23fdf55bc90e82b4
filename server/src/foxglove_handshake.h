#ifndef VO_SERVER_SRC_FOXGLOVE_HANDSHAKE_H_
#define VO_SERVER_SRC_FOXGLOVE_HANDSHAKE_H_

// What a Foxglove WebSocket upgrade request must carry: the subprotocol and,
// with --auth_tokens_file, a bearer token. Browsers cannot set headers on a
// WebSocket, so the token may also come as ?token= in the URL.

#include <string>
#include <vector>

#include "absl/strings/string_view.h"

namespace vo::server {

// True when the client offers foxglove.websocket.v1 (Sec-WebSocket-Protocol).
bool OffersFoxgloveSubprotocol(const std::vector<std::string>& requested);

// The value to authenticate, in the `authorization` header's form: the
// header itself when present, else "Bearer <token>" from the `token` query
// parameter of `resource` (path and query, percent-decoded), else empty.
std::string FoxgloveAuthorization(absl::string_view authorization_header,
                                  absl::string_view resource);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_FOXGLOVE_HANDSHAKE_H_
