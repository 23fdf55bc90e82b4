// vo_server's web view (--http_listen) over real HTTP on 127.0.0.1: the
// event stream of a run equals GetTrajectory, a stalled viewer neither slows
// tracking nor makes the server hold poses for it, tokens and owners are
// checked as on gRPC, and the limits answer with their codes.

#include <arpa/inet.h>
#include <gmock/gmock.h>
#include <google/protobuf/util/json_util.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "process_util.h"
#include "sample_session.h"
#include "test_support.h"
#include "vo/v1/visual_odometry.grpc.pb.h"
// Last: httplib pulls in <resolv.h>, whose `_res` macro breaks Eigen headers.
#include <httplib.h>

namespace vo::e2e {
namespace {

constexpr char kAliceToken[] = "alice-web-token-0123456789";
constexpr char kBobToken[] = "bob-web-token-0123456789";
constexpr int kSampleFrames = 30;

// A vo_server with the web view on an ephemeral port.
struct WebServerProcess {
  WebServerProcess(const std::string& dir, std::vector<std::string> flags)
      : http_port_file(dir + "/server.http_port") {
    flags.push_back("--http_listen=127.0.0.1:0");
    flags.push_back("--http_port_file=" + http_port_file);
    server = std::make_unique<ServerProcess>(dir, flags);
    EXPECT_TRUE(
        absl::SimpleAtoi(absl::StripAsciiWhitespace(ReadWholeFile(http_port_file)), &http_port));
  }
  httplib::Client Http() const { return httplib::Client("127.0.0.1", http_port); }

  std::string http_port_file;
  std::unique_ptr<ServerProcess> server;
  int http_port = 0;
};

std::vector<std::string> StreamArgs(const ServerProcess& server, std::vector<std::string> extra) {
  std::vector<std::string> argv = {VO_CLIENT_BINARY, "stream", "--server=" + server.address(),
                                   "--sequence=" + Sample(), "--json"};
  argv.insert(argv.end(), extra.begin(), extra.end());
  return argv;
}

// The first session id in /api/sessions, once one has processed a frame.
std::string WaitForSession(httplib::Client& http) {
  std::string id;
  PollUntil(
      [&] {
        httplib::Result r = http.Get("/api/sessions");
        vo::v1::ListSessionsResponse list;
        if (!r || r->status != 200 ||
            !google::protobuf::util::JsonStringToMessage(r->body, &list).ok() ||
            list.sessions().empty() || list.sessions(0).frames_processed() == 0) {
          return false;
        }
        id = list.sessions(0).session_id();
        return true;
      },
      absl::Seconds(20));
  return id;
}

// The `data:` payloads of `count` events of /events (from_frame = `from`).
std::vector<std::string> ReadEvents(int port, const std::string& id, int count, int from = 0) {
  std::vector<std::string> events;
  std::string buffer;
  httplib::Client http("127.0.0.1", port);
  http.set_read_timeout(20, 0);
  http.Get(absl::StrCat("/api/sessions/", id, "/events?from_frame=", from),
           [&](const char* data, size_t size) {
             buffer.append(data, size);
             for (size_t end; (end = buffer.find("\n\n")) != std::string::npos;) {
               for (absl::string_view line : absl::StrSplit(buffer.substr(0, end), '\n')) {
                 if (absl::ConsumePrefix(&line, "data: ")) events.emplace_back(line);
               }
               buffer.erase(0, end + 2);
             }
             return static_cast<int>(events.size()) < count;
           });
  return events;
}

std::string PoseJson(const vo::v1::PoseUpdate& pose) {
  std::string json;
  google::protobuf::util::JsonPrintOptions options;
  options.always_print_primitive_fields = true;
  EXPECT_TRUE(google::protobuf::util::MessageToJsonString(pose, &json, options).ok());
  return json;
}

TEST(WebView, EventsOfALiveRunEqualGetTrajectory) {
  const std::string dir = vo::testing::MakeTempDir("e2e_web");
  WebServerProcess web(dir, {});
  ChildProcess client(StreamArgs(*web.server, {"--rate_hz=20", "--keep_session"}),
                      dir + "/client.stdout", dir + "/client.stderr");
  httplib::Client http = web.Http();
  const std::string id = WaitForSession(http);
  ASSERT_FALSE(id.empty());
  const std::vector<std::string> events = ReadEvents(web.http_port, id, kSampleFrames);
  ASSERT_EQ(client.WaitFor(absl::Seconds(60)), 0) << client.Stderr();

  auto stub = vo::v1::VisualOdometry::NewStub(
      grpc::CreateChannel(web.server->address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  vo::v1::GetTrajectoryRequest request;
  request.set_session_id(id);
  vo::v1::GetTrajectoryResponse trajectory;
  ASSERT_TRUE(stub->GetTrajectory(&context, request, &trajectory).ok());
  ASSERT_EQ(trajectory.poses_size(), kSampleFrames);
  ASSERT_EQ(events.size(), static_cast<size_t>(kSampleFrames));
  for (int i = 0; i < kSampleFrames; ++i) {
    EXPECT_EQ(events[i], PoseJson(trajectory.poses(i))) << "frame " << i;
  }
  // The trajectory endpoint is GetTrajectory in JSON, from any frame on.
  httplib::Result tail = http.Get(absl::StrCat("/api/sessions/", id, "/trajectory?from_frame=25"));
  ASSERT_TRUE(tail && tail->status == 200);
  vo::v1::GetTrajectoryResponse parsed;
  ASSERT_TRUE(google::protobuf::util::JsonStringToMessage(tail->body, &parsed).ok());
  ASSERT_EQ(parsed.poses_size(), 5);
  EXPECT_EQ(PoseJson(parsed.poses(0)), PoseJson(trajectory.poses(25)));
}

// A socket that asks for /events and then reads nothing, with the smallest
// receive buffer the kernel allows, so the server's writes block at once.
int OpenStalledViewer(int port, const std::string& id) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  int small = 1024;
  setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof(small));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  EXPECT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  const std::string request =
      absl::StrCat("GET /api/sessions/", id, "/events?from_frame=0 HTTP/1.1\r\nHost: x\r\n\r\n");
  EXPECT_EQ(write(fd, request.data(), request.size()), static_cast<ssize_t>(request.size()));
  return fd;
}

// The first line of the answer on `fd`, or what arrived before `timeout`.
std::string ReadStatusLine(int fd, absl::Duration timeout) {
  std::string got;
  const absl::Time deadline = absl::Now() + timeout;
  while (got.find("\r\n") == std::string::npos && absl::Now() < deadline) {
    pollfd p{fd, POLLIN, 0};
    if (poll(&p, 1, 100) <= 0) continue;
    char c = 0;
    if (read(fd, &c, 1) != 1) break;
    got.push_back(c);
  }
  return got;
}

void CloseSession(const ServerProcess& server, const std::string& id) {
  vo::v1::CloseSessionRequest request;
  request.set_session_id(id);
  vo::v1::CloseSessionResponse closed;
  grpc::ClientContext context;
  EXPECT_TRUE(vo::v1::VisualOdometry::NewStub(
                  grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()))
                  ->CloseSession(&context, request, &closed)
                  .ok());
}

// The id of the session labelled `label`, once it exists.
std::string WaitForLabel(httplib::Client& http, const std::string& label) {
  std::string id;
  PollUntil(
      [&] {
        httplib::Result r = http.Get("/api/sessions");
        vo::v1::ListSessionsResponse list;
        if (!r || !google::protobuf::util::JsonStringToMessage(r->body, &list).ok()) return false;
        for (const vo::v1::SessionInfo& s : list.sessions()) {
          if (s.label() == label) id = s.session_id();
        }
        return !id.empty();
      },
      absl::Seconds(20));
  return id;
}

struct PairedRun {
  double stalled_fps = 0.0;  // the session with a viewer that reads nothing
  double other_fps = 0.0;    // the same frames at the same time, unwatched
  int64_t rss_growth_kib = 0;
  std::vector<std::string> events_after_stall;
};

// Two sessions stream the sample at the same moment (--start_at_unix_s), so
// load from elsewhere on the machine hits both alike; one of them has a
// viewer that asks for its events and reads none until the run is over.
PairedRun RunPair(const WebServerProcess& web, const std::string& dir, int round) {
  PairedRun run;
  const int64_t rss_before = ResidentKib(web.server->process().pid());
  const std::string start =
      absl::StrCat("--start_at_unix_s=", absl::ToUnixSeconds(absl::Now()) + 4);
  std::vector<std::unique_ptr<ChildProcess>> clients;
  for (const char* label : {"a", "b"}) {
    clients.push_back(std::make_unique<ChildProcess>(
        StreamArgs(*web.server,
                   {"--preload", "--keep_session", start, absl::StrCat("--label=", label, round)}),
        absl::StrCat(dir, "/", label, ".stdout"), absl::StrCat(dir, "/", label, ".stderr")));
  }
  httplib::Client http = web.Http();
  const int watched = round % 2;  // the roles swap every round
  const std::string ids[2] = {WaitForLabel(http, absl::StrCat("a", round)),
                              WaitForLabel(http, absl::StrCat("b", round))};
  const int fd = OpenStalledViewer(web.http_port, ids[watched]);
  double fps[2] = {0.0, 0.0};
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(clients[i]->WaitFor(absl::Seconds(60)), 0) << clients[i]->Stderr();
    fps[i] = JsonNumberField(LastLine(clients[i]->Stdout()), "fps").value_or(0.0);
  }
  run.stalled_fps = fps[watched];
  run.other_fps = fps[1 - watched];
  run.rss_growth_kib = ResidentKib(web.server->process().pid()) - rss_before;
  // The viewer reads again: every pose, once, in order, from the store.
  run.events_after_stall = ReadEvents(web.http_port, ids[watched], kSampleFrames);
  close(fd);
  for (const std::string& id : ids) CloseSession(*web.server, id);
  return run;
}

TEST(WebView, StalledViewerDoesNotSlowTrackingAndIsResynchronisedFromTheTrajectory) {
  const std::string dir = vo::testing::MakeTempDir("e2e_web");
  WebServerProcess web(dir, {});
  // The mean ratio over rounds that swap which session is watched; more
  // rounds only while it is short: a real slowdown never closes the gap.
  double ratio_sum = 0.0;
  int rounds = 0;
  while (rounds < 2 || (rounds < 4 && ratio_sum / rounds < 0.95)) {
    const PairedRun run = RunPair(web, dir, rounds);
    ASSERT_GT(run.other_fps, 0.0);
    ratio_sum += run.stalled_fps / run.other_fps;
    ++rounds;
    std::printf("round %d: %.2f fps with a stalled viewer, %.2f without\n", rounds, run.stalled_fps,
                run.other_fps);
    ASSERT_EQ(run.events_after_stall.size(), static_cast<size_t>(kSampleFrames));
    for (int i = 0; i < kSampleFrames; ++i) {
      EXPECT_TRUE(absl::StrContains(run.events_after_stall[i],
                                    absl::StrCat("{\"frameIndex\":\"", i, "\"")));
    }
    // Two sessions' engines and trajectories, not a copy of events per viewer.
    EXPECT_LT(run.rss_growth_kib, 96 * 1024);
  }
  EXPECT_GE(ratio_sum / rounds, 0.95);
}

std::string WriteTokens(const std::string& dir) {
  WriteWholeFile(dir + "/tokens.txt",
                 absl::StrCat("alice ", kAliceToken, "\nbob ", kBobToken, "\n"));
  WriteWholeFile(dir + "/alice.token", kAliceToken);
  return dir + "/tokens.txt";
}

TEST(WebView, TokensAndOwnersAreCheckedAsOnGrpc) {
  const std::string dir = vo::testing::MakeTempDir("e2e_web");
  WebServerProcess web(dir, {"--auth_tokens_file=" + WriteTokens(dir)});
  const CommandResult r = RunCommand(
      StreamArgs(*web.server, {"--keep_session", "--auth_token_file=" + dir + "/alice.token"}), dir,
      "alice");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string id = JsonStringField(LastLine(r.out), "session_id");
  ASSERT_FALSE(id.empty());
  const std::string trajectory = absl::StrCat("/api/sessions/", id, "/trajectory");
  httplib::Client http = web.Http();
  for (const std::string& path : {std::string("/"), std::string("/api/sessions"), trajectory}) {
    httplib::Result anonymous = http.Get(path);
    ASSERT_TRUE(anonymous);
    EXPECT_EQ(anonymous->status, 401) << path;
  }
  const httplib::Headers alice = {{"Authorization", absl::StrCat("Bearer ", kAliceToken)}};
  const httplib::Headers bob = {{"Authorization", absl::StrCat("Bearer ", kBobToken)}};
  EXPECT_EQ(http.Get(trajectory, bob)->status, 403);
  EXPECT_EQ(http.Get(absl::StrCat("/api/sessions/", id, "/events"), bob)->status, 403);
  EXPECT_EQ(http.Get("/api/sessions", bob)->body, "{\"sessions\":[]}");
  httplib::Result own = http.Get("/api/sessions", alice);
  EXPECT_TRUE(absl::StrContains(own->body, id));
  httplib::Result poses = http.Get(trajectory, alice);
  EXPECT_EQ(poses->status, 200);
  EXPECT_EQ(http.Get("/api/sessions/0123456789abcdef0123456789abcdef/trajectory", alice)->status,
            404);
  // A browser: ?token= becomes an HttpOnly cookie, and the cookie is enough.
  httplib::Result page = http.Get(absl::StrCat("/sessions/", id, "?token=", kAliceToken));
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 303);
  const std::string cookie = page->get_header_value("Set-Cookie");
  EXPECT_TRUE(absl::StrContains(cookie, "HttpOnly")) << cookie;
  const std::string pair = cookie.substr(0, cookie.find(';'));
  EXPECT_EQ(http.Get(trajectory, {{"Cookie", pair}})->status, 200);
  EXPECT_EQ(http.Get(trajectory, {{"Cookie", "vo_token=wrong-token-0123456789"}})->status, 401);
}

TEST(WebView, LimitsAnswerWithTheirCodes) {
  const std::string dir = vo::testing::MakeTempDir("e2e_web");
  WebServerProcess web(dir, {"--max_viewers=1"});
  const CommandResult r = RunCommand(StreamArgs(*web.server, {"--keep_session"}), dir, "client");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string id = JsonStringField(LastLine(r.out), "session_id");
  httplib::Client http = web.Http();
  EXPECT_EQ(http.Get("/no/such/page")->status, 404);
  EXPECT_EQ(http.Get("/api/sessions/unknown/trajectory")->status, 404);
  EXPECT_EQ(http.Get("/static/nothing.js")->status, 404);
  EXPECT_EQ(http.Get("/?" + std::string(4000, 'a'))->status, 414);
  httplib::Headers big;
  for (int i = 0; i < 10; ++i) big.emplace(absl::StrCat("X-Filler-", i), std::string(1000, 'b'));
  EXPECT_EQ(http.Get("/", big)->status, 431);
  EXPECT_EQ(http.Get("/metrics")->status, 200);
  // One viewer at a time: a second one is refused while the first watches.
  // The first counts once its answer has begun, so wait for its status line
  // before asking for a second (which, accepted, would stream and never end).
  const int fd = OpenStalledViewer(web.http_port, id);
  EXPECT_THAT(ReadStatusLine(fd, absl::Seconds(10)), ::testing::HasSubstr(" 200 "));
  http.set_read_timeout(3, 0);  // an accepted stream then ends the call
  EXPECT_TRUE(PollUntil(
      [&] {
        httplib::Result second = http.Get(absl::StrCat("/api/sessions/", id, "/events"));
        return second && second->status == 503;
      },
      absl::Seconds(10)));
  close(fd);
}

TEST(WebView, ServesHttpsWithTheGrpcCertificate) {
  const std::string dir = vo::testing::MakeTempDir("e2e_web");
  const CommandResult cert =
      RunCommand({"/usr/bin/openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                  "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", dir + "/key.pem", "-out",
                  dir + "/cert.pem", "-days", "1", "-subj", "/CN=localhost", "-addext",
                  "subjectAltName=IP:127.0.0.1,DNS:localhost"},
                 dir, "openssl", absl::Seconds(60));
  ASSERT_EQ(cert.exit_code, 0) << cert.err;
  WebServerProcess web(dir, {"--tls_cert=" + dir + "/cert.pem", "--tls_key=" + dir + "/key.pem"});
  httplib::SSLClient https("127.0.0.1", web.http_port);
  https.set_ca_cert_path((dir + "/cert.pem").c_str());
  https.enable_server_certificate_verification(true);
  httplib::Result r = https.Get("/api/sessions");
  ASSERT_TRUE(r) << httplib::to_string(r.error());
  EXPECT_EQ(r->status, 200);
  EXPECT_EQ(r->body, "{\"sessions\":[]}");
  // Plain HTTP on the HTTPS port gets no page.
  httplib::Result plain = web.Http().Get("/api/sessions");
  EXPECT_TRUE(!plain || plain->status != 200);
}

}  // namespace
}  // namespace vo::e2e
