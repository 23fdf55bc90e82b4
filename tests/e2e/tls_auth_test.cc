// vo_server and vo_client over TLS, mutual TLS and bearer tokens. The
// certificates are made at test time with the openssl command-line tool in
// a temporary folder (no key is ever committed): a CA, a server certificate
// for 127.0.0.1 / localhost, a client certificate, and a second, unrelated CA.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "process_util.h"
#include "test_support.h"

namespace vo::e2e {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;

constexpr char kOpenssl[] = "/usr/bin/openssl";
constexpr char kAliceToken[] = "alice-e2e-token-0123456789";
constexpr char kBobToken[] = "bob-e2e-token-0123456789";

struct Pki {
  std::string ca;           // signs server and client
  std::string server_cert;  // SAN IP:127.0.0.1, DNS:localhost
  std::string server_key;
  std::string client_cert;
  std::string client_key;
  std::string other_ca;  // signs nothing we use
};

// Runs openssl; false (with a test failure) when it fails.
bool Openssl(const std::string& dir, const std::string& tag, std::vector<std::string> args) {
  args.insert(args.begin(), kOpenssl);
  const CommandResult r = RunCommand(args, dir, tag, absl::Seconds(60));
  EXPECT_EQ(r.exit_code, 0) << "openssl " << tag << ":\n" << r.err;
  return r.exit_code == 0;
}

// P-256 keys: quick to generate, and every TLS stack accepts them.
std::vector<std::string> NewKeyArgs(const std::string& key_path) {
  return {"-newkey", "ec",      "-pkeyopt", "ec_paramgen_curve:prime256v1",
          "-nodes",  "-keyout", key_path};
}

bool MakeCa(const std::string& dir, const std::string& name) {
  std::vector<std::string> args = {"req", "-x509"};
  for (const std::string& a : NewKeyArgs(dir + "/" + name + ".key")) args.push_back(a);
  for (const std::string& a :
       {std::string("-out"), dir + "/" + name + ".pem", std::string("-days"), std::string("1"),
        std::string("-subj"), "/CN=" + name, std::string("-addext"),
        std::string("basicConstraints=critical,CA:TRUE"), std::string("-addext"),
        std::string("keyUsage=critical,keyCertSign,cRLSign")}) {
    args.push_back(a);
  }
  return Openssl(dir, name, args);
}

bool MakeLeaf(const std::string& dir, const std::string& name, const std::string& serial,
              const std::string& extensions) {
  std::vector<std::string> req = {"req"};
  for (const std::string& a : NewKeyArgs(dir + "/" + name + ".key")) req.push_back(a);
  for (const std::string& a :
       {std::string("-out"), dir + "/" + name + ".csr", std::string("-subj"), "/CN=" + name}) {
    req.push_back(a);
  }
  if (!Openssl(dir, name + "_req", req)) return false;
  WriteWholeFile(dir + "/" + name + ".ext", extensions);
  return Openssl(dir, name + "_sign",
                 {"x509", "-req", "-in", dir + "/" + name + ".csr", "-CA", dir + "/ca.pem",
                  "-CAkey", dir + "/ca.key", "-set_serial", serial, "-days", "1", "-out",
                  dir + "/" + name + ".pem", "-extfile", dir + "/" + name + ".ext"});
}

// Empty fields when openssl is missing or fails (the caller skips/fails).
Pki MakePki(const std::string& dir) {
  Pki pki;
  if (!std::filesystem::exists(kOpenssl)) return pki;
  if (!MakeCa(dir, "ca") || !MakeCa(dir, "other_ca") ||
      !MakeLeaf(dir, "server", "1",
                "subjectAltName=IP:127.0.0.1,DNS:localhost\nextendedKeyUsage=serverAuth\n") ||
      !MakeLeaf(dir, "client", "2", "extendedKeyUsage=clientAuth\n")) {
    return pki;
  }
  pki.ca = dir + "/ca.pem";
  pki.other_ca = dir + "/other_ca.pem";
  pki.server_cert = dir + "/server.pem";
  pki.server_key = dir + "/server.key";
  pki.client_cert = dir + "/client.pem";
  pki.client_key = dir + "/client.key";
  return pki;
}

#define VO_REQUIRE_PKI(pki)                                                    \
  do {                                                                         \
    if (!std::filesystem::exists(kOpenssl)) GTEST_SKIP() << "no " << kOpenssl; \
    ASSERT_FALSE((pki).ca.empty()) << "could not make test certificates";      \
  } while (0)

// A 5-frame copy of the sample: enough for a real stream, quick.
std::string ShortSequence(const std::string& dir) {
  const std::string seq = dir + "/seq";
  MakeSubsequence(vo::testing::RepoDataDir("kitti00_sample"), 0, 5, seq);
  return seq;
}

std::vector<std::string> ServerTlsFlags(const Pki& pki) {
  return {"--tls_cert=" + pki.server_cert, "--tls_key=" + pki.server_key};
}

CommandResult Client(const std::string& dir, const std::string& tag,
                     std::vector<std::string> args) {
  args.insert(args.begin(), VO_CLIENT_BINARY);
  args.push_back("--rpc_timeout_s=10");
  return RunCommand(args, dir, tag, absl::Seconds(120));
}

CommandResult Health(const ServerProcess& server, const std::string& dir, const std::string& tag,
                     const std::vector<std::string>& flags) {
  std::vector<std::string> args = {"health", "--server=" + server.address()};
  args.insert(args.end(), flags.begin(), flags.end());
  return Client(dir, tag, args);
}

CommandResult Stream(const ServerProcess& server, const std::string& dir, const std::string& tag,
                     const std::string& sequence, const std::vector<std::string>& flags) {
  std::vector<std::string> args = {"stream", "--server=" + server.address(),
                                   "--sequence=" + sequence, "--max_reconnects=0", "--json"};
  args.insert(args.end(), flags.begin(), flags.end());
  return Client(dir, tag, args);
}

TEST(TlsAuth, ClientsNeedTheRightCaToReachATlsServer) {
  const std::string dir = vo::testing::MakeTempDir("e2e_tls");
  const Pki pki = MakePki(dir);
  VO_REQUIRE_PKI(pki);
  ServerProcess server(dir, ServerTlsFlags(pki));
  ASSERT_GT(server.port(), 0);
  EXPECT_THAT(server.Log(), HasSubstr("TLS"));

  const CommandResult ok = Health(server, dir, "health_ca", {"--tls_ca=" + pki.ca});
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
  EXPECT_THAT(ok.out, HasSubstr("SERVING"));
  const CommandResult stream =
      Stream(server, dir, "stream_ca", ShortSequence(dir), {"--tls_ca=" + pki.ca});
  ASSERT_EQ(stream.exit_code, 0) << stream.err;
  EXPECT_EQ(JsonNumberField(LastLine(stream.out), "frames").value_or(-1), 5);

  // Plaintext against TLS, and TLS with roots that did not sign the server:
  // the handshake fails, the call is UNAVAILABLE, the client exits 1.
  const CommandResult plaintext = Health(server, dir, "health_plain", {});
  EXPECT_EQ(plaintext.exit_code, 1) << plaintext.err;
  EXPECT_THAT(plaintext.err, HasSubstr("UNAVAILABLE"));
  const CommandResult wrong_ca =
      Health(server, dir, "health_wrong_ca", {"--tls_ca=" + pki.other_ca});
  EXPECT_EQ(wrong_ca.exit_code, 1) << wrong_ca.err;
  EXPECT_THAT(wrong_ca.err, HasSubstr("UNAVAILABLE"));
  const CommandResult wrong_ca_stream =
      Stream(server, dir, "stream_wrong_ca", ShortSequence(dir), {"--tls_ca=" + pki.other_ca});
  EXPECT_EQ(wrong_ca_stream.exit_code, 1) << wrong_ca_stream.err;

  // Unusable files are flag errors (exit 2) naming the flag, before any call.
  const CommandResult missing =
      Health(server, dir, "health_missing_ca", {"--tls_ca=" + dir + "/nope.pem"});
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_THAT(missing.err, HasSubstr("--tls_ca"));
  const CommandResult not_pem =
      Health(server, dir, "health_key_as_ca", {"--tls_ca=" + pki.server_key});
  EXPECT_EQ(not_pem.exit_code, 2);
  EXPECT_THAT(not_pem.err, HasSubstr("holds no PEM CERTIFICATE"));
}

TEST(TlsAuth, MutualTlsRefusesAClientWithoutACertificate) {
  const std::string dir = vo::testing::MakeTempDir("e2e_mtls");
  const Pki pki = MakePki(dir);
  VO_REQUIRE_PKI(pki);
  std::vector<std::string> flags = ServerTlsFlags(pki);
  flags.push_back("--tls_client_ca=" + pki.ca);
  ServerProcess server(dir, flags);
  ASSERT_GT(server.port(), 0);
  EXPECT_THAT(server.Log(), HasSubstr("mutual TLS"));

  const CommandResult no_cert = Health(server, dir, "health_no_cert", {"--tls_ca=" + pki.ca});
  EXPECT_EQ(no_cert.exit_code, 1) << no_cert.err;
  EXPECT_THAT(no_cert.err, HasSubstr("UNAVAILABLE"));
  const std::vector<std::string> with_cert = {"--tls_ca=" + pki.ca, "--tls_cert=" + pki.client_cert,
                                              "--tls_key=" + pki.client_key};
  const CommandResult health = Health(server, dir, "health_cert", with_cert);
  EXPECT_EQ(health.exit_code, 0) << health.err;
  const CommandResult stream = Stream(server, dir, "stream_cert", ShortSequence(dir), with_cert);
  EXPECT_EQ(stream.exit_code, 0) << stream.err;

  const CommandResult half = Health(server, dir, "health_cert_no_key",
                                    {"--tls_ca=" + pki.ca, "--tls_cert=" + pki.client_cert});
  EXPECT_EQ(half.exit_code, 2);
  EXPECT_THAT(half.err, HasSubstr("--tls_cert and --tls_key go together"));
}

TEST(TlsAuth, BearerTokensOverTheWire) {
  const std::string dir = vo::testing::MakeTempDir("e2e_auth");
  const Pki pki = MakePki(dir);
  VO_REQUIRE_PKI(pki);
  const std::string tokens = dir + "/tokens.txt";
  WriteWholeFile(
      tokens, absl::StrCat("# principal token\nalice ", kAliceToken, "\n\nbob ", kBobToken, "\n"));
  WriteWholeFile(dir + "/alice.token", absl::StrCat(kAliceToken, "\n"));
  WriteWholeFile(dir + "/bob.token", kBobToken);
  WriteWholeFile(dir + "/wrong.token", "not-a-configured-token-xyz");
  std::vector<std::string> flags = ServerTlsFlags(pki);
  flags.push_back("--auth_tokens_file=" + tokens);
  ServerProcess server(dir, flags);
  ASSERT_GT(server.port(), 0);
  const std::string ca = "--tls_ca=" + pki.ca;
  const std::string sequence = ShortSequence(dir);

  const CommandResult alice =
      Stream(server, dir, "stream_alice", sequence,
             {ca, "--auth_token_file=" + dir + "/alice.token", "--keep_session"});
  ASSERT_EQ(alice.exit_code, 0) << alice.err;
  EXPECT_EQ(JsonNumberField(LastLine(alice.out), "frames").value_or(-1), 5);

  const CommandResult anonymous = Stream(server, dir, "stream_no_token", sequence, {ca});
  EXPECT_EQ(anonymous.exit_code, 1);
  EXPECT_THAT(anonymous.err, HasSubstr("UNAUTHENTICATED"));
  const CommandResult wrong = Client(dir, "sessions_wrong_token",
                                     {"sessions", "--server=" + server.address(), ca,
                                      "--auth_token_file=" + dir + "/wrong.token"});
  EXPECT_EQ(wrong.exit_code, 1);
  EXPECT_THAT(wrong.err, HasSubstr("UNAUTHENTICATED"));

  // Probes need no token.
  const CommandResult health = Health(server, dir, "health_no_token", {ca});
  EXPECT_EQ(health.exit_code, 0) << health.err;
  EXPECT_THAT(health.out, HasSubstr("SERVING"));

  // Alice's kept session is listed for alice only.
  const CommandResult alice_list = Client(dir, "sessions_alice",
                                          {"sessions", "--server=" + server.address(), ca,
                                           "--auth_token_file=" + dir + "/alice.token", "--json"});
  EXPECT_EQ(alice_list.exit_code, 0) << alice_list.err;
  EXPECT_EQ(JsonNumberField(LastLine(alice_list.out), "sessions").value_or(-1), 1);
  const CommandResult bob_list = Client(dir, "sessions_bob",
                                        {"sessions", "--server=" + server.address(), ca,
                                         "--auth_token_file=" + dir + "/bob.token", "--json"});
  EXPECT_EQ(bob_list.exit_code, 0) << bob_list.err;
  EXPECT_EQ(JsonNumberField(LastLine(bob_list.out), "sessions").value_or(-1), 0);

  // Bob cannot follow alice's session.
  const std::string first_line = alice_list.out.substr(0, alice_list.out.find('\n'));
  const std::string id = JsonStringField(first_line, "session_id");
  ASSERT_FALSE(id.empty()) << alice_list.out;
  const CommandResult bob_watch =
      Client(dir, "watch_bob",
             {"watch", "--server=" + server.address(), ca,
              "--auth_token_file=" + dir + "/bob.token", "--session=" + id});
  EXPECT_EQ(bob_watch.exit_code, 1);
  EXPECT_THAT(bob_watch.err, HasSubstr("PERMISSION_DENIED"));

  // Neither token nor image bytes reach the log.
  const std::string log = server.Log();
  EXPECT_THAT(log, Not(HasSubstr(kAliceToken)));
  EXPECT_THAT(log, Not(HasSubstr(kBobToken)));
  EXPECT_THAT(log, Not(HasSubstr("not-a-configured-token-xyz")));
  EXPECT_THAT(log, HasSubstr("principal 'alice'"));
}

// Not TLS, but the same issue: the server ends old Track streams with
// DEADLINE_EXCEEDED and vo_client resumes the session on a new stream.
TEST(StreamLimits, MaxStreamDurationEndsStreamsAndTheClientResumes) {
  const std::string dir = vo::testing::MakeTempDir("e2e_duration");
  ServerProcess server(dir, {"--max_stream_duration_s=1"});
  ASSERT_GT(server.port(), 0);
  // 30 frames at 10 Hz: about 3 s, so at least two streams are cut.
  const CommandResult stream = Client(dir, "stream_duration",
                                      {"stream", "--server=" + server.address(),
                                       "--sequence=" + vo::testing::RepoDataDir("kitti00_sample"),
                                       "--rate_hz=10", "--max_reconnects=3", "--json"});
  ASSERT_EQ(stream.exit_code, 0) << stream.err;
  const std::string summary = LastLine(stream.out);
  EXPECT_EQ(JsonNumberField(summary, "frames").value_or(-1), 30);
  EXPECT_GE(JsonNumberField(summary, "reconnects").value_or(-1), 1) << summary;
  EXPECT_THAT(server.Log(), HasSubstr("DEADLINE_EXCEEDED"));
}

TEST(TlsAuth, BadSecurityFilesAreStartupErrorsNamingTheFlag) {
  const std::string dir = vo::testing::MakeTempDir("e2e_badfiles");
  const Pki pki = MakePki(dir);
  VO_REQUIRE_PKI(pki);
  auto start = [&](const std::string& tag, std::vector<std::string> flags) {
    flags.insert(flags.begin(), {VO_SERVER_BINARY, "--listen=127.0.0.1:0"});
    return RunCommand(flags, dir, tag, absl::Seconds(60));
  };
  const CommandResult missing =
      start("missing_cert", {"--tls_cert=" + dir + "/nope.pem", "--tls_key=" + pki.server_key});
  EXPECT_EQ(missing.exit_code, 2);
  EXPECT_THAT(missing.err, HasSubstr("--tls_cert: cannot read"));
  const CommandResult no_key = start("no_key", {"--tls_cert=" + pki.server_cert});
  EXPECT_EQ(no_key.exit_code, 2);
  EXPECT_THAT(no_key.err, HasSubstr("tls_cert and tls_key go together"));
  const CommandResult mismatch =
      start("mismatch", {"--tls_cert=" + pki.server_cert, "--tls_key=" + pki.client_key});
  EXPECT_EQ(mismatch.exit_code, 2);
  EXPECT_THAT(mismatch.err, HasSubstr("is not the key of the certificate"));
  const CommandResult bad_ca =
      start("bad_client_ca", {"--tls_cert=" + pki.server_cert, "--tls_key=" + pki.server_key,
                              "--tls_client_ca=" + pki.server_key});
  EXPECT_EQ(bad_ca.exit_code, 2);
  EXPECT_THAT(bad_ca.err, HasSubstr("--tls_client_ca"));

  WriteWholeFile(dir + "/bad_tokens.txt",
                 absl::StrCat("alice ", kAliceToken, "\nbob ", kBobToken, " extra\n"));
  const CommandResult tokens =
      start("bad_tokens", {"--auth_tokens_file=" + dir + "/bad_tokens.txt"});
  EXPECT_EQ(tokens.exit_code, 2);
  EXPECT_THAT(tokens.err, HasSubstr("line 2: expected 'principal token'"));
  EXPECT_THAT(tokens.err, Not(HasSubstr(kBobToken)));
  const CommandResult no_tokens =
      start("missing_tokens", {"--auth_tokens_file=" + dir + "/nope.txt"});
  EXPECT_EQ(no_tokens.exit_code, 2);
  EXPECT_THAT(no_tokens.err, HasSubstr("--auth_tokens_file"));
}

}  // namespace
}  // namespace vo::e2e
