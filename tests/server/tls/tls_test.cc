// Built-in TLS (tls/tls.h) with self-signed certificates made at test time
// through the OpenSSL C API: the contexts and their errors, HTTPS to the
// HttpServer with a Beast SSL client that verifies the certificate, TLS
// ingest through the feed client library, what a plain-text client, a client
// that never handshakes and a client with the wrong CA get, and the real
// binary end to end (serve with tls_cert/tls_key, feed --ca, HTTPS GET).
#include "tls/tls.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/x509.h>
#include <openssl/x509v3.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <boost/asio/connect.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/ssl/stream.hpp>
#include <boost/beast/core.hpp>
// GCC 12 with the sanitizers reports a false -Wmaybe-uninitialized inside
// Beast's response parser (boost::optional in content_length_unchecked).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <boost/beast/http.hpp>
#pragma GCC diagnostic pop
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <future>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "client/feed.h"
#include "ingest/ingest_server.h"
#include "metrics/metrics.h"
#include "net/http_server.h"
#include "storage/ingest_writer.h"
#include "storage/store.h"
#include "support/http_client.h"
#include "support/live_service.h"
#include "support/process.h"
#include "support/temp_dir.h"
#include "support/wait_for.h"
#include "wire/ingest_protocol.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
using tcp = net::ip::tcp;
using nlohmann::json;

constexpr double kT0 = 1.7e9;                          // a valid sample time (2023-11)
constexpr auto kWaitLimit = std::chrono::seconds(20);  // a hung test fails instead
constexpr auto kShortTimeout = 300ms;                  // read / hello timeout in the timeout tests

// ------------------------------------------------------- certificates ---

// Writes a self-signed EC P-256 certificate (CN `cn`, subjectAltName `san`,
// e.g. "IP:127.0.0.1,DNS:localhost", valid from an hour ago for a day, CA so
// that it can be its own trust anchor) and its unencrypted key as PEM.
void MakeSelfSigned(const std::string& cert_path, const std::string& key_path,
                    const std::string& cn, const std::string& san) {
  EVP_PKEY_CTX* kctx = EVP_PKEY_CTX_new_from_name(nullptr, "EC", nullptr);
  ASSERT_NE(kctx, nullptr);
  EVP_PKEY* key = nullptr;
  ASSERT_EQ(EVP_PKEY_keygen_init(kctx), 1);
  ASSERT_EQ(EVP_PKEY_CTX_set_group_name(kctx, "P-256"), 1);
  ASSERT_EQ(EVP_PKEY_generate(kctx, &key), 1);
  EVP_PKEY_CTX_free(kctx);

  X509* x = X509_new();
  ASSERT_NE(x, nullptr);
  X509_set_version(x, 2);  // v3
  static long serial = 1;
  ASSERT_EQ(ASN1_INTEGER_set(X509_get_serialNumber(x), serial++), 1);
  X509_gmtime_adj(X509_getm_notBefore(x), -3600);
  X509_gmtime_adj(X509_getm_notAfter(x), 86400);
  ASSERT_EQ(X509_set_pubkey(x, key), 1);
  X509_NAME* name = X509_get_subject_name(x);
  ASSERT_EQ(
      X509_NAME_add_entry_by_txt(name, "CN", MBSTRING_ASC,
                                 reinterpret_cast<const unsigned char*>(cn.c_str()), -1, -1, 0),
      1);
  ASSERT_EQ(X509_set_issuer_name(x, name), 1);
  X509V3_CTX v3;
  X509V3_set_ctx_nodb(&v3);
  X509V3_set_ctx(&v3, x, x, nullptr, nullptr, 0);
  const std::pair<int, std::string> exts[] = {{NID_basic_constraints, "critical,CA:TRUE"},
                                              {NID_subject_key_identifier, "hash"},
                                              {NID_subject_alt_name, san}};
  for (const auto& [nid, value] : exts) {
    X509_EXTENSION* ext = X509V3_EXT_conf_nid(nullptr, &v3, nid, value.c_str());
    ASSERT_NE(ext, nullptr) << value;
    ASSERT_EQ(X509_add_ext(x, ext, -1), 1);
    X509_EXTENSION_free(ext);
  }
  ASSERT_GT(X509_sign(x, key, EVP_sha256()), 0);

  std::FILE* f = std::fopen(cert_path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  ASSERT_EQ(PEM_write_X509(f, x), 1);
  std::fclose(f);
  f = std::fopen(key_path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  ASSERT_EQ(PEM_write_PrivateKey(f, key, nullptr, nullptr, 0, nullptr, nullptr), 1);
  std::fclose(f);
  X509_free(x);
  EVP_PKEY_free(key);
}

// The certificates of a test: the server's (127.0.0.1 and localhost), an
// unrelated one (the "wrong CA"), and one that names another host only.
struct Certs {
  explicit Certs(const test_support::TempDir& dir)
      : cert(dir.file("cert.pem")),
        key(dir.file("key.pem")),
        other_cert(dir.file("other_cert.pem")),
        other_key(dir.file("other_key.pem")),
        elsewhere_cert(dir.file("elsewhere_cert.pem")),
        elsewhere_key(dir.file("elsewhere_key.pem")) {}

  void Make() {
    MakeSelfSigned(cert, key, "localhost", "IP:127.0.0.1,DNS:localhost");
    MakeSelfSigned(other_cert, other_key, "other", "IP:127.0.0.1,DNS:localhost");
    MakeSelfSigned(elsewhere_cert, elsewhere_key, "elsewhere", "DNS:elsewhere.example");
  }

  std::string cert, key, other_cert, other_key, elsewhere_cert, elsewhere_key;
};

std::shared_ptr<TlsContext> ServerContext(const std::string& cert, const std::string& key) {
  auto ctx = MakeServerTlsContext(cert, key);
  EXPECT_TRUE(ctx.ok()) << ctx.error().message;
  return ctx ? ctx.value() : nullptr;
}

std::shared_ptr<TlsContext> ClientContext(const std::string& ca) {
  auto ctx = MakeClientTlsContext(ca);
  EXPECT_TRUE(ctx.ok()) << ctx.error().message;
  return ctx ? ctx.value() : nullptr;
}

// ------------------------------------------------------------ clients ---

struct HttpsReply {
  std::string error;  // empty: a response arrived
  int status = 0;
  std::string body;
  std::string shutdown_error;  // empty: close_notify went both ways
};

// One HTTPS request with a Beast SSL client that verifies the server against
// `ca` and `host` (SNI and name check), on 127.0.0.1:port. Everything runs
// under kWaitLimit (io_context::run_for), so a hang fails the test.
HttpsReply Https(std::uint16_t port, TlsContext& client, const std::string& method,
                 const std::string& target, const std::string& token = "",
                 const std::string& body = "", const std::string& host = "127.0.0.1") {
  net::io_context ioc;
  net::ssl::stream<beast::tcp_stream> stream(ioc, client.native());
  HttpsReply out;
  if (auto e = SetTlsPeerName(stream.native_handle(), host)) {
    out.error = e->message;
    return out;
  }
  http::request<http::string_body> req{http::string_to_verb(method), target, 11};
  req.set(http::field::host, host);
  if (!token.empty()) req.set(http::field::authorization, "Bearer " + token);
  if (!body.empty()) {
    req.set(http::field::content_type, "application/json");
    req.body() = body;
  }
  req.prepare_payload();
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  const auto fail = [&](const char* what, beast::error_code ec) {
    out.error = std::string(what) + ": " + ec.message();
  };
  beast::get_lowest_layer(stream).async_connect(
      tcp::endpoint(net::ip::make_address("127.0.0.1"), port), [&](beast::error_code ec) {
        if (ec) return fail("connect", ec);
        stream.async_handshake(net::ssl::stream_base::client, [&](beast::error_code hec) {
          if (hec) return fail("handshake", hec);
          http::async_write(stream, req, [&](beast::error_code wec, std::size_t) {
            if (wec) return fail("write", wec);
            http::async_read(stream, buffer, res, [&](beast::error_code rec, std::size_t) {
              if (rec) return fail("read", rec);
              out.status = static_cast<int>(res.result_int());
              out.body = res.body();
              beast::get_lowest_layer(stream).expires_after(5s);
              stream.async_shutdown([&](beast::error_code sec) {
                if (sec) out.shutdown_error = sec.message();
              });
            });
          });
        });
      });
  ioc.run_for(kWaitLimit);
  if (out.error.empty() && out.status == 0) out.error = "no answer";
  return out;
}

// A plain TCP client: sends raw bytes, reads until the server closes.
using RawClient = test_support::HttpClient;

// test_support::WaitFor with this file's limit.
template <class Pred>
bool WaitFor(Pred&& pred, std::chrono::milliseconds timeout = kWaitLimit) {
  return test_support::WaitFor(std::forward<Pred>(pred), timeout);
}

// -------------------------------------------------------- the contexts ---

class TlsContextTest : public ::testing::Test {
 protected:
  void SetUp() override { ASSERT_NO_FATAL_FAILURE(certs_.Make()); }
  test_support::TempDir dir_{"servodrift_tls_test_"};
  Certs certs_{dir_};
};

TEST_F(TlsContextTest, ServerContextLoadsAMatchingCertificateAndKey) {
  auto ctx = MakeServerTlsContext(certs_.cert, certs_.key);
  ASSERT_TRUE(ctx.ok()) << ctx.error().message;
  EXPECT_NE(SSL_CTX_get0_certificate((*ctx)->native().native_handle()), nullptr);
  // TLS 1.2 is the floor.
  EXPECT_EQ(SSL_CTX_get_min_proto_version((*ctx)->native().native_handle()), TLS1_2_VERSION);
}

TEST_F(TlsContextTest, BadCertificateOrKeyIsAnErrorNamingTheFile) {
  const std::string missing = dir_.file("missing.pem");
  auto ctx = MakeServerTlsContext(missing, certs_.key);
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(ctx.error().name(), "tls_config");
  EXPECT_EQ(ctx.error().message,
            "cannot read the TLS certificate '" + missing + "': No such file or directory");

  ctx = MakeServerTlsContext(certs_.cert, missing);
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(ctx.error().message,
            "cannot read the TLS private key '" + missing + "': No such file or directory");

  const std::string garbage = dir_.file("garbage.pem");
  std::ofstream(garbage) << "not a certificate\n";
  ctx = MakeServerTlsContext(garbage, certs_.key);
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(ctx.error().message.rfind("cannot load the TLS certificate '" + garbage + "': ", 0), 0u)
      << ctx.error().message;

  ctx = MakeServerTlsContext(certs_.cert, garbage);
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(ctx.error().message.rfind("cannot load the TLS private key '" + garbage + "': ", 0), 0u)
      << ctx.error().message;

  // A key that is not the certificate's.
  ctx = MakeServerTlsContext(certs_.cert, certs_.other_key);
  ASSERT_FALSE(ctx.ok());
  EXPECT_EQ(
      ctx.error().message.rfind("the TLS private key '" + certs_.other_key +
                                    "' does not match the certificate '" + certs_.cert + "': ",
                                0),
      0u)
      << ctx.error().message;

  auto client = MakeClientTlsContext(missing);
  ASSERT_FALSE(client.ok());
  EXPECT_EQ(client.error().message,
            "cannot read the CA file '" + missing + "': No such file or directory");
  client = MakeClientTlsContext(garbage);
  ASSERT_FALSE(client.ok());
  EXPECT_EQ(client.error().message.rfind("cannot load the CA file '" + garbage + "': ", 0), 0u)
      << client.error().message;
}

// ------------------------------------------------------------ HTTPS ---

class HttpsTest : public TlsContextTest {
 protected:
  void Start(ServerLimits limits = {}) {
    HttpServerOptions o;
    o.limits = limits;
    o.io_threads = 2;
    o.tls = ServerContext(certs_.cert, certs_.key);
    ASSERT_NE(o.tls, nullptr);
    server_ = std::make_unique<HttpServer>(
        o,
        [this](Request req, Reply reply) {
          if (req.path == "/slow") {
            slow_started_ = true;
            workers_.emplace_back([reply] {
              // Late on purpose: the request is in flight while the test
              // shuts the server down, which must still answer it.
              std::this_thread::sleep_for(300ms);
              reply(Response::Text(200, "slow done"));
            });
            return;
          }
          if (req.path == "/stream") {
            auto n = std::make_shared<int>(0);
            Response r;
            r.content_type = "text/csv";
            r.stream = [n]() -> std::optional<std::string> {
              if (*n == 3) return std::nullopt;
              return "chunk" + std::to_string((*n)++) + "\n";
            };
            return reply(std::move(r));
          }
          if (req.path == "/poll") {
            // A long-lived stream (as Server-Sent Events): "nothing yet" until
            // released, one chunk, then nothing until the server stops.
            auto sent = std::make_shared<bool>(false);
            Response r;
            r.content_type = "text/event-stream";
            r.stream_poll = 20ms;
            r.stream = [this, sent]() -> std::optional<std::string> {
              poll_calls_++;
              if (*sent || !poll_release_.load()) return std::string();
              *sent = true;
              return std::string("tick\n");
            };
            return reply(std::move(r));
          }
          reply(Response::Text(200, req.method + " " + req.path + " " + req.body));
        },
        &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    port_ = bound->port;
    client_ = ClientContext(certs_.cert);
    ASSERT_NE(client_, nullptr);
  }
  void TearDown() override {
    if (server_) server_->Shutdown(1000ms);
    for (auto& t : workers_) t.join();
  }

  Metrics metrics_;
  std::unique_ptr<HttpServer> server_;
  std::shared_ptr<TlsContext> client_;
  std::uint16_t port_ = 0;
  std::atomic<bool> slow_started_{false};
  std::atomic<bool> poll_release_{false};
  std::atomic<int> poll_calls_{0};
  std::vector<std::thread> workers_;
};

TEST_F(HttpsTest, RequestWithTheCaSucceedsByIpAndByName) {
  ASSERT_NO_FATAL_FAILURE(Start());
  HttpsReply r = Https(port_, *client_, "POST", "/echo", "", "hello");
  EXPECT_EQ(r.error, "");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "POST /echo hello");
  EXPECT_EQ(r.shutdown_error, "");  // the server answered our close_notify
  r = Https(port_, *client_, "GET", "/by-name", "", "", "localhost");
  EXPECT_EQ(r.error, "");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "GET /by-name ");
  // Chunked streaming goes through the TLS stream as well.
  r = Https(port_, *client_, "GET", "/stream");
  EXPECT_EQ(r.error, "");
  EXPECT_EQ(r.body, "chunk0\nchunk1\nchunk2\n");
}

TEST_F(HttpsTest, WrongCaOrWrongNameFailsVerification) {
  ASSERT_NO_FATAL_FAILURE(Start());
  auto wrong = ClientContext(certs_.other_cert);
  ASSERT_NE(wrong, nullptr);
  HttpsReply r = Https(port_, *wrong, "GET", "/x");
  EXPECT_EQ(r.status, 0);
  EXPECT_NE(r.error.find("handshake: certificate verify failed"), std::string::npos) << r.error;
  // Trusted certificate, but it does not name the host asked for.
  r = Https(port_, *client_, "GET", "/x", "", "", "elsewhere.example");
  EXPECT_EQ(r.status, 0);
  EXPECT_NE(r.error.find("certificate verify failed"), std::string::npos) << r.error;
  // The server is unharmed.
  r = Https(port_, *client_, "GET", "/after");
  EXPECT_EQ(r.status, 200) << r.error;
}

TEST_F(HttpsTest, PlainHttpClientIsClosedAndTheServerKeepsServing) {
  ASSERT_NO_FATAL_FAILURE(Start());
  RawClient c(port_);
  ASSERT_TRUE(c.connected());
  ASSERT_TRUE(c.Send("GET /plain HTTP/1.1\r\nHost: x\r\n\r\n"));
  auto got = c.ReadUntilClosed(5s);
  ASSERT_TRUE(got) << "the server did not close the plain-text connection";
  EXPECT_EQ(got->find("HTTP/1.1"), std::string::npos) << *got;  // no plain answer
  const HttpsReply r = Https(port_, *client_, "GET", "/after");
  EXPECT_EQ(r.status, 200) << r.error;
  EXPECT_TRUE(WaitFor([&] { return server_->live_connections() == 0; }));
}

TEST_F(HttpsTest, ClientThatNeverHandshakesIsCutOffByTheReadTimeout) {
  ServerLimits limits;
  limits.read_timeout = kShortTimeout;
  ASSERT_NO_FATAL_FAILURE(Start(limits));
  const auto t0 = std::chrono::steady_clock::now();
  RawClient c(port_);
  ASSERT_TRUE(c.connected());
  auto got = c.ReadUntilClosed(5s);
  const auto elapsed = std::chrono::steady_clock::now() - t0;
  ASSERT_TRUE(got) << "a silent client was not cut off";
  EXPECT_EQ(*got, "");
  EXPECT_GE(elapsed, kShortTimeout);
  EXPECT_TRUE(WaitFor([&] { return server_->live_connections() == 0; }));
  // A client that does handshake is served.
  const HttpsReply r = Https(port_, *client_, "GET", "/after");
  EXPECT_EQ(r.status, 200) << r.error;
}

TEST_F(HttpsTest, ConnectionBeyondTheCapIsClosedWithoutAPlainAnswer) {
  ServerLimits limits;
  limits.max_connections = 1;
  limits.reserved_connections = 0;
  ASSERT_NO_FATAL_FAILURE(Start(limits));
  RawClient holder(port_);  // in its handshake (read timeout 30 s)
  ASSERT_TRUE(holder.connected());
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 1; }));
  const HttpsReply r = Https(port_, *client_, "GET", "/over");
  EXPECT_EQ(r.status, 0);
  EXPECT_NE(r.error.find("handshake"), std::string::npos) << r.error;
  EXPECT_EQ(metrics_.connections_refused.value(), 1u);
  RawClient extra(port_);
  auto got = extra.ReadUntilClosed(5s);
  ASSERT_TRUE(got);
  EXPECT_EQ(*got, "");  // not the plain-text 503
  EXPECT_EQ(metrics_.connections_refused.value(), 2u);
}

TEST_F(HttpsTest, GracefulShutdownFinishesATlsRequestInFlight) {
  ASSERT_NO_FATAL_FAILURE(Start());
  auto pending =
      std::async(std::launch::async, [&] { return Https(port_, *client_, "GET", "/slow"); });
  ASSERT_TRUE(WaitFor([&] { return slow_started_.load(); }));
  server_->Shutdown(5000ms);  // waits for the answer and the TLS close
  const HttpsReply r = pending.get();
  EXPECT_EQ(r.error, "");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "slow done");
  EXPECT_EQ(r.shutdown_error, "");
  EXPECT_EQ(server_->live_connections(), 0u);
}

// A polled stream over TLS: the session waits on its timer between "nothing
// yet" answers, sends the chunk once released, and a shutdown ends the body
// (last chunk) and closes with close_notify both ways, within the drain.
TEST_F(HttpsTest, PolledStreamWaitsThenShutdownEndsItCleanly) {
  ASSERT_NO_FATAL_FAILURE(Start());
  auto pending =
      std::async(std::launch::async, [&] { return Https(port_, *client_, "GET", "/poll"); });
  ASSERT_TRUE(WaitFor([&] { return poll_calls_.load() >= 5; }));  // waited on its timer
  poll_release_ = true;
  const int calls = poll_calls_.load();
  ASSERT_TRUE(WaitFor([&] { return poll_calls_.load() >= calls + 5; }));  // and idles again
  const auto t0 = std::chrono::steady_clock::now();
  server_->Shutdown(5000ms);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 3s);
  const HttpsReply r = pending.get();
  EXPECT_EQ(r.error, "");
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(r.body, "tick\n");
  EXPECT_EQ(r.shutdown_error, "");
  EXPECT_EQ(server_->live_connections(), 0u);
}

// ---------------------------------------------------------- TLS ingest ---

// The samples of a small CSV source: t = kT0 + i s, angles a few degrees.
std::string SampleCsv(int n) {
  std::string csv = "t,theta_x,theta_y\n";
  for (int i = 0; i < n; ++i) {
    csv += std::to_string(static_cast<long long>(kT0) + i) + "," + std::to_string(i % 10) + ".5,-" +
           std::to_string(i % 7) + ".25\n";
  }
  return csv;
}

class TlsIngestTest : public TlsContextTest {
 protected:
  void SetUp() override {
    TlsContextTest::SetUp();
    db_ = dir_.file("ingest.db");
    auto store = Store::Open(db_);
    ASSERT_TRUE(store.ok()) << store.error().message;
    ASSERT_TRUE((*store)->CreateTable("T1", 45.0).ok());
    RunSpec spec;
    spec.gyro_serial = "G1";
    spec.table_name = "T1";
    auto run = (*store)->CreateRun(spec);
    ASSERT_TRUE(run.ok()) << run.error().message;
    run_ = run->id;
    token_ = run->ingest_token;
    writer_ = std::make_unique<IngestWriter>(std::move(store).value(), &metrics_);
  }

  void StartServer(ServerLimits limits = {}) {
    IngestServerOptions o;
    o.listen = {"127.0.0.1", 0};
    o.limits = limits;
    o.tls = ServerContext(certs_.cert, certs_.key);
    ASSERT_NE(o.tls, nullptr);
    server_ = std::make_unique<IngestServer>(o, writer_.get(), &metrics_);
    auto bound = server_->Start();
    ASSERT_TRUE(bound.ok()) << bound.error().message;
    port_ = bound->port;
  }

  void TearDown() override {
    if (server_) server_->Shutdown(2000ms);
    if (writer_) writer_->Stop();
    server_.reset();
  }

  FeedOptions Options(const std::string& ca, const std::string& host = "127.0.0.1") {
    FeedOptions o;
    o.host = host;
    o.port = port_;
    o.hello.run = run_;
    o.hello.token = token_;
    o.tls = true;
    o.ca_file = ca;
    o.connect_timeout = 20s;
    o.hello_timeout = 5s;
    o.backoff_initial = 10ms;
    o.backoff_max = 100ms;
    return o;
  }

  FeedSummary Feed(const FeedOptions& o, int samples) {
    const std::string path = dir_.file("feed.csv");
    std::ofstream(path, std::ios::binary) << SampleCsv(samples);
    auto source = FdLineSource::Open(path, false);
    EXPECT_TRUE(source.ok());
    if (!source) return {};
    return RunFeed(o, **source);
  }

  std::int64_t StoredSamples() {
    auto reader = StoreReader::Open(db_);
    EXPECT_TRUE(reader.ok());
    if (!reader) return -1;
    auto info = (*reader)->GetRun(run_);
    EXPECT_TRUE(info.ok());
    return info ? info->samples : -1;
  }

  std::string db_;
  Metrics metrics_;
  std::unique_ptr<IngestWriter> writer_;
  std::unique_ptr<IngestServer> server_;
  std::uint16_t port_ = 0;
  std::int64_t run_ = 0;
  std::string token_;
};

TEST_F(TlsIngestTest, FeedWithTheCaGetsEverySampleAckedAndStored) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  constexpr int kSamples = 500;
  const FeedSummary s = Feed(Options(certs_.cert), kSamples);
  ASSERT_FALSE(s.error) << s.error->name() << ": " << s.error->message;
  EXPECT_EQ(s.sent, kSamples);
  EXPECT_EQ(s.acked, kSamples);
  EXPECT_EQ(s.rejected(), 0);
  EXPECT_EQ(s.connections, 1);
  EXPECT_EQ(FeedExitCode(s), kFeedExitOk);
  ASSERT_TRUE(s.last_acked_t);
  EXPECT_EQ(*s.last_acked_t, kT0 + kSamples - 1);
  EXPECT_EQ(StoredSamples(), kSamples);
  EXPECT_TRUE(WaitFor([&] { return server_->live_connections() == 0; }));

  // By host name (DNS SAN and SNI): the resume skips what is stored already.
  const FeedSummary again = Feed(Options(certs_.cert, "localhost"), kSamples);
  ASSERT_FALSE(again.error) << again.error->name() << ": " << again.error->message;
  EXPECT_EQ(again.skipped, kSamples);
  EXPECT_EQ(StoredSamples(), kSamples);
}

TEST_F(TlsIngestTest, WrongCaOrNameEndsTheFeedAtOnceWithATlsError) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const auto t0 = std::chrono::steady_clock::now();
  FeedSummary s = Feed(Options(certs_.other_cert), 10);
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "tls");
  EXPECT_NE(s.error->message.find("certificate verify failed"), std::string::npos)
      << s.error->message;
  EXPECT_EQ(FeedExitCode(s), kFeedExitFailed);
  EXPECT_EQ(s.connections, 0);
  // Not retried until connect_timeout (20 s).
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 10s);

  // Our certificate is trusted, but its names do not include this host.
  server_->Shutdown(2000ms);
  server_.reset();
  IngestServerOptions o;
  o.listen = {"127.0.0.1", 0};
  o.tls = ServerContext(certs_.elsewhere_cert, certs_.elsewhere_key);
  server_ = std::make_unique<IngestServer>(o, writer_.get(), &metrics_);
  auto bound = server_->Start();
  ASSERT_TRUE(bound.ok());
  port_ = bound->port;
  s = Feed(Options(certs_.elsewhere_cert), 10);
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "tls");
  EXPECT_NE(s.error->message.find("certificate verify failed: IP address mismatch"),
            std::string::npos)
      << s.error->message;
  EXPECT_EQ(StoredSamples(), 0);
}

TEST_F(TlsIngestTest, UnusableCaFileIsATlsError) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  const FeedSummary s = Feed(Options(dir_.file("no-such-ca.pem")), 10);
  ASSERT_TRUE(s.error);
  EXPECT_EQ(s.error->name(), "tls");
  EXPECT_NE(s.error->message.find("cannot read the CA file"), std::string::npos)
      << s.error->message;
  EXPECT_EQ(s.sent, 0);
}

TEST_F(TlsIngestTest, PlainClientIsClosedWithoutAnAnswerAndTheServerKeepsServing) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  {
    RawClient c(port_);
    ASSERT_TRUE(c.connected());
    Hello h;
    h.run = run_;
    h.token = token_;
    ASSERT_TRUE(c.Send(FormatHello(h) + "\n" + std::to_string(kT0) + ",1,2\n"));
    auto got = c.ReadUntilClosed(5s);
    ASSERT_TRUE(got) << "the server did not close the plain-text connection";
    EXPECT_EQ(got->find("\"ok\""), std::string::npos) << *got;
  }
  EXPECT_EQ(StoredSamples(), 0);
  const FeedSummary s = Feed(Options(certs_.cert), 20);
  ASSERT_FALSE(s.error) << s.error->message;
  EXPECT_EQ(s.acked, 20);
  EXPECT_EQ(StoredSamples(), 20);
}

TEST_F(TlsIngestTest, ClientThatNeverHandshakesIsCutOffByTheHelloTimeout) {
  ServerLimits limits;
  limits.read_timeout = kShortTimeout;
  ASSERT_NO_FATAL_FAILURE(StartServer(limits));
  const auto t0 = std::chrono::steady_clock::now();
  RawClient c(port_);
  ASSERT_TRUE(c.connected());
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 1; }));
  auto got = c.ReadUntilClosed(5s);
  const auto elapsed = std::chrono::steady_clock::now() - t0;
  ASSERT_TRUE(got) << "a silent client was not cut off";
  EXPECT_EQ(*got, "");
  EXPECT_GE(elapsed, kShortTimeout);
  EXPECT_TRUE(WaitFor([&] { return server_->live_connections() == 0; }));
}

TEST_F(TlsIngestTest, ShutdownDuringAHandshakeClosesTheConnection) {
  ASSERT_NO_FATAL_FAILURE(StartServer());  // hello timeout 30 s
  RawClient c(port_);
  ASSERT_TRUE(c.connected());
  ASSERT_TRUE(WaitFor([&] { return server_->live_connections() == 1; }));
  const auto t0 = std::chrono::steady_clock::now();
  server_->Shutdown(5000ms);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);  // not the drain limit
  EXPECT_EQ(server_->live_connections(), 0u);
  EXPECT_TRUE(c.ReadUntilClosed(1s));
}

// ---------------------------------------------------- the real binary ---

class ServeTlsTest : public test_support::LiveServiceTest {
 protected:
  void SetUp() override {
    LiveServiceTest::SetUp();
    ASSERT_NO_FATAL_FAILURE(certs_.Make());
  }
  void WriteConfig(const std::string& cert, const std::string& key) {
    std::ofstream(Path("tls.conf"))
        << "# TLS on both listeners\ntls_cert = " << cert << "\ntls_key = " << key << "\n";
  }
  Certs certs_{dir_};
};

TEST_F(ServeTlsTest, FeedWithCaAndHttpsGetSeeTheSamples) {
  WriteConfig(certs_.cert, certs_.key);
  ASSERT_NO_FATAL_FAILURE(StartServer({"--config", Path("tls.conf")}));
  {
    const std::string log = server_->err();
    const std::size_t at = log.find("listening http=");
    ASSERT_NE(at, std::string::npos);
    const std::string line = log.substr(at, log.find('\n', at) - at);
    EXPECT_EQ(line.substr(line.size() - 7), " tls=on") << line;
  }
  auto client = ClientContext(certs_.cert);
  ASSERT_NE(client, nullptr);
  HttpsReply r = Https(http_port_, *client, "POST", "/api/v1/tables", test_support::kAdminToken,
                       json{{"name", "T"}, {"latitude_deg", 45.0}}.dump());
  ASSERT_EQ(r.status, 201) << r.error << r.body;
  r = Https(http_port_, *client, "POST", "/api/v1/runs", test_support::kAdminToken,
            json{{"gyro", "G"}, {"table", "T"}}.dump());
  ASSERT_EQ(r.status, 201) << r.error << r.body;
  const json run = json::parse(r.body);
  const std::int64_t id = run.at("id").get<std::int64_t>();
  const std::string token = run.at("ingest_token").get<std::string>();

  constexpr int kSamples = 50;
  const std::string csv = SampleCsv(kSamples);
  std::ofstream(Path("feed.csv"), std::ios::binary) << csv;
  std::vector<std::string> argv = FeedArgs(id, token, Path("feed.csv"));
  argv.insert(argv.end() - 1, {"--ca", certs_.cert});
  test_support::Process feed(argv, Path("feed.out"), Path("feed.err"));
  ASSERT_EQ(feed.Wait(60s), kFeedExitOk) << feed.err();

  r = Https(http_port_, *client, "GET", "/api/v1/runs/" + std::to_string(id));
  ASSERT_EQ(r.status, 200) << r.error;
  EXPECT_EQ(json::parse(r.body).value("samples", -1), kSamples);

  // curl, verifying with the same CA, gets the samples as CSV.
  test_support::Process curl({"/usr/bin/curl", "-sS", "--fail", "--cacert", certs_.cert,
                              "https://127.0.0.1:" + std::to_string(http_port_) + "/api/v1/runs/" +
                                  std::to_string(id) + "/samples?format=csv"},
                             Path("curl.out"), Path("curl.err"));
  ASSERT_EQ(curl.Wait(30s), 0) << curl.err();
  EXPECT_EQ(test_support::CountLines(curl.out()), static_cast<std::size_t>(kSamples) + 1);

  // simulate --live takes the same flags: 0.01 days at 1 Hz into a second run.
  r = Https(http_port_, *client, "POST", "/api/v1/runs", test_support::kAdminToken,
            json{{"gyro", "G2"}, {"table", "T"}}.dump());
  ASSERT_EQ(r.status, 201) << r.error << r.body;
  const json run2 = json::parse(r.body);
  test_support::Process sim(
      {SERVODRIFT_BINARY, "simulate", "--live", "--days", "0.01", "--rate-hz", "1", "--speed",
       "1e6", "--server", "localhost:" + std::to_string(ingest_port_), "--run",
       std::to_string(run2.at("id").get<std::int64_t>()), "--token",
       run2.at("ingest_token").get<std::string>(), "--ca", certs_.cert},
      Path("sim_live.out"), Path("sim_live.err"));
  ASSERT_EQ(sim.Wait(60s), kFeedExitOk) << sim.err();
  r = Https(http_port_, *client, "GET",
            "/api/v1/runs/" + std::to_string(run2.at("id").get<std::int64_t>()));
  ASSERT_EQ(r.status, 200) << r.error;
  EXPECT_EQ(json::parse(r.body).value("samples", -1), 864);  // 0.01 d × 86400 s × 1 Hz

  // The wrong CA: exit 2 at once, with the reason.
  argv = FeedArgs(id, token, Path("feed.csv"));
  argv.insert(argv.end() - 1, {"--ca", certs_.other_cert});
  test_support::Process wrong(argv, Path("wrong.out"), Path("wrong.err"));
  ASSERT_EQ(wrong.Wait(30s), kFeedExitFailed) << wrong.err();
  EXPECT_NE(wrong.err().find("certificate verify failed"), std::string::npos) << wrong.err();

  // Plain feed to the TLS port never gets a hello through (exit 2, unreachable).
  argv = FeedArgs(id, token, Path("feed.csv"));
  argv[argv.size() - 2] = "1";  // --connect-timeout 1
  test_support::Process plain(argv, Path("plain.out"), Path("plain.err"));
  ASSERT_EQ(plain.Wait(30s), kFeedExitFailed) << plain.err();
  EXPECT_NE(plain.err().find("unreachable"), std::string::npos) << plain.err();
}

TEST_F(ServeTlsTest, UnreadableCertificateStopsTheStart) {
  const std::string missing = Path("missing.pem");
  WriteConfig(missing, certs_.key);
  test_support::Process serve(
      {SERVODRIFT_BINARY, "serve", "--config", Path("tls.conf"), "--db", Path("lab.db"),
       "--http-listen", "127.0.0.1:0", "--ingest-listen", "127.0.0.1:0"},
      Path("serve.out"), Path("serve.err"));
  ASSERT_EQ(serve.Wait(30s), 1) << serve.err();
  EXPECT_NE(serve.err().find("cannot read the TLS certificate '" + missing +
                             "': No such file or directory"),
            std::string::npos)
      << serve.err();
  EXPECT_EQ(serve.err().find("listening"), std::string::npos);

  // A key that does not match.
  WriteConfig(certs_.cert, certs_.other_key);
  test_support::Process mismatch(
      {SERVODRIFT_BINARY, "serve", "--config", Path("tls.conf"), "--db", Path("lab.db"),
       "--http-listen", "127.0.0.1:0", "--ingest-listen", "127.0.0.1:0"},
      Path("serve2.out"), Path("serve2.err"));
  ASSERT_EQ(mismatch.Wait(30s), 1) << mismatch.err();
  EXPECT_NE(mismatch.err().find("does not match the certificate"), std::string::npos)
      << mismatch.err();

  // Only the certificate in the file: a config error naming the line.
  std::ofstream(Path("tls.conf")) << "tls_cert = " << certs_.cert << "\n";
  test_support::Process half(
      {SERVODRIFT_BINARY, "serve", "--config", Path("tls.conf"), "--db", Path("lab.db")},
      Path("serve3.out"), Path("serve3.err"));
  ASSERT_EQ(half.Wait(30s), 1) << half.err();
  EXPECT_NE(half.err().find(Path("tls.conf") + ":1: tls_cert is set but tls_key is not"),
            std::string::npos)
      << half.err();
}

}  // namespace
}  // namespace servodrift::server
