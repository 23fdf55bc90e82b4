#include "tls.h"

#include <grpcpp/security/server_credentials.h>
#include <openssl/bio.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>

#include <fstream>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace vo::server {
namespace {

absl::StatusOr<std::string> ReadPem(absl::string_view flag, const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::InvalidArgumentError(absl::StrCat("--", flag, ": cannot read '", path, "'"));
  }
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// The first certificate in `pem`, or null.
X509* ParseCertificate(const std::string& pem) {
  BIO* bio = BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size()));
  if (bio == nullptr) return nullptr;
  X509* cert = PEM_read_bio_X509(bio, nullptr, nullptr, nullptr);
  BIO_free(bio);
  return cert;
}

EVP_PKEY* ParsePrivateKey(const std::string& pem) {
  BIO* bio = BIO_new_mem_buf(pem.data(), static_cast<int>(pem.size()));
  if (bio == nullptr) return nullptr;
  // An empty passphrase callback result: encrypted keys fail here instead
  // of OpenSSL prompting on the terminal.
  EVP_PKEY* key = PEM_read_bio_PrivateKey(
      bio, nullptr, [](char*, int, int, void*) { return 0; }, nullptr);
  BIO_free(bio);
  return key;
}

absl::Status CheckCertificateAndKey(const TlsFiles& files, const std::string& cert_pem,
                                    const std::string& key_pem) {
  X509* cert = ParseCertificate(cert_pem);
  if (cert == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("--tls_cert: '", files.cert_file, "' holds no PEM certificate"));
  }
  EVP_PKEY* key = ParsePrivateKey(key_pem);
  absl::Status status;
  if (key == nullptr) {
    status = absl::InvalidArgumentError(
        absl::StrCat("--tls_key: '", files.key_file, "' holds no unencrypted PEM private key"));
  } else if (X509_check_private_key(cert, key) != 1) {
    status = absl::InvalidArgumentError(absl::StrCat("--tls_key: '", files.key_file,
                                                     "' is not the key of the certificate in '",
                                                     files.cert_file, "'"));
  }
  EVP_PKEY_free(key);
  X509_free(cert);
  return status;
}

}  // namespace

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerTlsCredentials(
    const TlsFiles& files) {
  if (files.cert_file.empty() || files.key_file.empty()) {
    return absl::InvalidArgumentError("--tls_cert and --tls_key go together");
  }
  absl::StatusOr<std::string> cert = ReadPem("tls_cert", files.cert_file);
  if (!cert.ok()) return cert.status();
  absl::StatusOr<std::string> key = ReadPem("tls_key", files.key_file);
  if (!key.ok()) return key.status();
  if (absl::Status s = CheckCertificateAndKey(files, *cert, *key); !s.ok()) return s;

  grpc::SslServerCredentialsOptions options;
  options.pem_key_cert_pairs.push_back({*key, *cert});
  if (!files.client_ca_file.empty()) {
    absl::StatusOr<std::string> roots = ReadPem("tls_client_ca", files.client_ca_file);
    if (!roots.ok()) return roots.status();
    X509* root = ParseCertificate(*roots);
    if (root == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat("--tls_client_ca: '", files.client_ca_file, "' holds no PEM certificate"));
    }
    X509_free(root);
    options.pem_root_certs = *roots;
    // Mutual TLS: the handshake fails unless the client presents a
    // certificate that chains to these roots.
    options.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::SslServerCredentials(options);
  if (credentials == nullptr) return absl::InvalidArgumentError("gRPC refused the TLS files");
  return credentials;
}

}  // namespace vo::server
