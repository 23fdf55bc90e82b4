#include "tls.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "absl/status/status.h"
#include "test_support.h"

namespace vo::server {
namespace {

using ::testing::HasSubstr;

std::string WriteFile(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string path = dir + "/" + name;
  std::ofstream(path) << text;
  return path;
}

// Real certificates are made with openssl in tests/e2e/tls_auth_test.cc;
// these are the failures that need no certificate at all.
TEST(MakeServerTlsCredentials, UnusableFilesAreInvalidArgumentNamingTheFlag) {
  const std::string dir = vo::testing::MakeTempDir("tls_test");
  const std::string not_pem = WriteFile(dir, "not_pem.txt", "hello\n");
  const std::string missing = dir + "/missing.pem";

  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> creds =
      MakeServerTlsCredentials(TlsFiles{missing, not_pem, ""});
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(creds.status().message(), HasSubstr("--tls_cert: cannot read '" + missing));

  creds = MakeServerTlsCredentials(TlsFiles{not_pem, not_pem, ""});
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(creds.status().message(), HasSubstr("--tls_cert: '" + not_pem + "' holds no PEM"));

  creds = MakeServerTlsCredentials(TlsFiles{not_pem, "", ""});
  EXPECT_EQ(creds.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(creds.status().message(), HasSubstr("go together"));
}

}  // namespace
}  // namespace vo::server
