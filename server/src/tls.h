#ifndef VO_SERVER_SRC_TLS_H_
#define VO_SERVER_SRC_TLS_H_

// Server TLS credentials from PEM files (--tls_cert, --tls_key,
// --tls_client_ca).

#include <grpcpp/security/server_credentials.h>

#include <memory>
#include <string>

#include "absl/status/statusor.h"

namespace vo::server {

struct TlsFiles {
  std::string cert_file;       // PEM certificate chain, leaf first
  std::string key_file;        // PEM private key of the leaf
  std::string client_ca_file;  // PEM roots; set: clients must present a cert they sign
};

// Reads and checks the files before gRPC sees them, so a typo or a key that
// does not belong to the certificate is a startup error naming the flag
// rather than a listener that silently fails every handshake.
// InvalidArgument naming the flag and the file.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerTlsCredentials(
    const TlsFiles& files);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_TLS_H_
