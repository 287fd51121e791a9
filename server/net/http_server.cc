// Beast HTTP/1.1 server (see net/http_server.h). Structure after Beast's
// advanced_server example: the listener (net/listener.h) owns the acceptor
// and hands each connection to a session kept alive by its pending operation
// (shared_from_this), a strand per connection. Unlike the example it drains
// on shutdown.
#include "net/http_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <cctype>
#include <climits>
#include <cstdint>
#include <exception>
#include <mutex>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "metrics/metrics.h"
#include "net/listener.h"
#include "tls/tls.h"

namespace servodrift::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;

constexpr char kServerName[] = "servodrift/" SERVODRIFT_VERSION;
// How long a closing TLS connection waits for the client's close_notify.
constexpr auto kTlsShutdownTimeout = std::chrono::seconds(1);
// What a connection over the cap gets before it is closed.
const std::string& RefusedResponse() {
  static const std::string kResponse = [] {
    const std::string body =
        Response::Error(core::ErrorCode::kTooManyConnections, "connection limit reached").body;
    return "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
           "Connection: close\r\nRetry-After: 1\r\nContent-Length: " +
           std::to_string(body.size()) + "\r\n\r\n" + body;
  }();
  return kResponse;
}
// A connection in the reserve must send its request head within this time
// (or read_timeout, if shorter): the reserve is for quick probes and admin
// calls, and a slow client must not hold a reserved slot for long.
constexpr auto kReservedHeadTimeout = std::chrono::milliseconds(2000);
// Send buffer of a connection carrying a long-lived stream: what a client
// that stopped reading can make the kernel hold for it, bytes.
constexpr int kStreamSendBufferBytes = 64 * 1024;

}  // namespace

// Everything a session needs from the server. Declared before the listener
// (and its io_context) in Impl so that it outlives the handlers the context
// destroys.
struct ServerState {
  RequestHandler handler;
  ServerLimits limits;
  Metrics* metrics = nullptr;
  std::shared_ptr<TlsContext> tls;                       // null: plain HTTP
  std::function<bool(const Request&)> reserved_request;  // see HttpServerOptions
  std::vector<std::string> trusted_proxies;              // see HttpServerOptions
  std::atomic<bool> stopping{false};
  mutable std::mutex mu;
  std::size_t streams = 0;  // guarded by mu
};

namespace {

Request ToRequest(http::request<http::string_body>&& in, const std::string& remote) {
  Request r =
      MakeRequest(std::string(in.method_string()), std::string(in.target()), std::move(in.body()));
  r.remote = remote;
  for (const auto& field : in) {
    std::string name(field.name_string());
    for (char& c : name) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    auto [it, inserted] = r.headers.emplace(std::move(name), std::string(field.value()));
    if (!inserted) it->second += ", " + std::string(field.value());
  }
  return r;
}

}  // namespace

// One HTTP connection, registered with the server's Listener (which counts
// it against its address until it is destroyed).
class Session : public Listener::Connection, public std::enable_shared_from_this<Session> {
 public:
  // `reserved`: accepted beyond max_connections, serves one reserved request
  // (HttpServerOptions::reserved_request) and nothing else. Register it with
  // the listener before Start.
  Session(tcp::socket&& socket, ServerState& state, bool reserved)
      : stream_(std::move(socket), state.tls.get()),
        timer_(stream_.get_executor()),
        state_(state),
        reserved_(reserved) {}

  ~Session() override {
    if (!holds_stream_) return;
    std::lock_guard lock(state_.mu);
    --state_.streams;
  }

  // Starts the session on its strand.
  void Start() {
    remote_ = remote();
    net::dispatch(stream_.get_executor(),
                  beast::bind_front_handler(&Session::DoHandshake, shared_from_this()));
  }

  // Shutdown: an idle connection (waiting for a request) is closed; a busy
  // one closes after its answer. Called on any thread.
  void NotifyShutdown() override {
    net::post(stream_.get_executor(), [self = shared_from_this()] {
      if (!self->busy_) self->stream_.cancel();
      self->timer_.cancel();  // a waiting stream ends its body (WriteChunk sees stopping)
    });
  }

  // The drain period is over: the connection is dropped. Any thread.
  void Abort() override {
    net::post(stream_.get_executor(), [self = shared_from_this()] {
      beast::error_code ec;
      self->stream_.socket().close(ec);
    });
  }

 private:
  // TLS: the handshake, under the read timeout (a client that connects and
  // never handshakes is cut off like one that never sends a request). It is
  // idle time for NotifyShutdown (busy_ false): a shutdown cancels it.
  void DoHandshake() {
    if (!stream_.is_tls()) return DoRead();
    if (state_.stopping.load()) return Close();
    stream_.expires_after(HeadTimeout());
    stream_.tls()->async_handshake(
        net::ssl::stream_base::server, [self = shared_from_this()](beast::error_code ec) {
          if (ec) {
            spdlog::debug("http: TLS handshake failed: {}", ec.message());
            return self->Close();
          }
          self->tls_established_ = true;
          self->DoRead();
        });
  }

  // The deadline of the TLS handshake and of a request: the read timeout, or
  // for a reserved connection the shorter kReservedHeadTimeout.
  std::chrono::milliseconds HeadTimeout() const {
    return reserved_ ? std::min<std::chrono::milliseconds>(state_.limits.read_timeout,
                                                           kReservedHeadTimeout)
                     : state_.limits.read_timeout;
  }

  void DoRead() {
    busy_ = false;
    if (state_.stopping.load()) return Close();
    parser_.emplace();
    parser_->header_limit(static_cast<std::uint32_t>(
        std::min<std::size_t>(state_.limits.header_limit_bytes, UINT32_MAX)));
    parser_->body_limit(state_.limits.body_limit_bytes);
    stream_.expires_after(HeadTimeout());
    http::async_read_header(stream_, buffer_, *parser_,
                            beast::bind_front_handler(&Session::OnHeader, shared_from_this()));
  }

  // A client that sent `Expect: 100-continue` (curl does for bodies over
  // 1 MB) waits for "100 Continue" before sending the body — about a second
  // if never answered. The header has passed its limits here; a declared
  // body over the limit already failed with body_limit (413, body unread).
  void OnHeader(beast::error_code ec, std::size_t) {
    if (!ec && !SupportedTransferCoding()) {
      // The body cannot be delimited: answer and close, never read it as the
      // next request (request smuggling).
      return SendError(core::ErrorCode::kNotImplemented,
                       "Transfer-Encoding '" +
                           std::string(parser_->get()[http::field::transfer_encoding]) +
                           "' is not supported (only chunked)");
    }
    if (ec || parser_->is_done()) return OnRead(ec, 0);
    const auto expect = parser_->get()[http::field::expect];
    if (beast::iequals(expect, "100-continue")) {
      static constexpr std::string_view kContinue = "HTTP/1.1 100 Continue\r\n\r\n";
      net::async_write(stream_, net::buffer(kContinue.data(), kContinue.size()),
                       [self = shared_from_this()](beast::error_code wec, std::size_t) {
                         if (wec) return self->Close();
                         self->ReadBody();
                       });
      return;
    }
    ReadBody();
  }

  // No Transfer-Encoding, or exactly "chunked" (one coding, any case).
  bool SupportedTransferCoding() const {
    const auto& h = parser_->get();
    std::size_t n = 0;
    for (auto it = h.find(http::field::transfer_encoding);
         it != h.end() && it->name() == http::field::transfer_encoding; ++it) {
      ++n;
      beast::string_view v = it->value();
      while (!v.empty() && (v.front() == ' ' || v.front() == '\t')) v.remove_prefix(1);
      while (!v.empty() && (v.back() == ' ' || v.back() == '\t')) v.remove_suffix(1);
      if (n > 1 || !beast::iequals(v, "chunked")) return false;
    }
    return true;
  }

  void ReadBody() {
    http::async_read(stream_, buffer_, *parser_,
                     beast::bind_front_handler(&Session::OnRead, shared_from_this()));
  }

  void OnRead(beast::error_code ec, std::size_t) {
    if (ec == http::error::end_of_stream || ec == net::error::operation_aborted ||
        ec == beast::error::timeout || ec == net::error::connection_reset ||
        ec == net::error::eof) {
      if (ec == beast::error::timeout) spdlog::debug("http: read timeout, closing connection");
      return Close();
    }
    if (ec == http::error::body_limit) {
      return SendError(core::ErrorCode::kPayloadTooLarge,
                       "request body over the limit of " +
                           std::to_string(state_.limits.body_limit_bytes) + " bytes");
    }
    if (ec == http::error::header_limit) {
      return SendError(core::ErrorCode::kHeaderTooLarge,
                       "request header over the limit of " +
                           std::to_string(state_.limits.header_limit_bytes) + " bytes");
    }
    if (ec) {
      if (ec.category() == http::make_error_code(http::error::bad_target).category()) {
        return SendError(core::ErrorCode::kBadRequest, "malformed HTTP request: " + ec.message());
      }
      return Close();
    }
    busy_ = true;
    http::request<http::string_body> msg = parser_->release();
    version_ = msg.version();
    keep_alive_ = msg.keep_alive();
    Request req = ToRequest(std::move(msg), remote_);
    if (std::find(state_.trusted_proxies.begin(), state_.trusted_proxies.end(), remote_) !=
        state_.trusted_proxies.end()) {
      beast::error_code aec;
      const auto client = net::ip::make_address(req.Header("x-real-ip"), aec);
      if (!aec) req.remote = client.to_string();
    }
    if (reserved_) {
      // One request on a reserved connection, and only a reserved one.
      keep_alive_ = false;
      if (!state_.reserved_request || !state_.reserved_request(req)) {
        if (state_.metrics != nullptr) {
          state_.metrics->connections_refused.Inc(RefusalReasonName(RefusalReason::kReservedOnly));
        }
        Response r =
            Response::Error(core::ErrorCode::kTooManyConnections, "connection limit reached");
        r.headers.emplace_back("Retry-After", "1");
        return Write(std::move(r));
      }
    }
    // The reply may come from any thread; it hops back onto this strand.
    auto replied = std::make_shared<std::atomic<bool>>(false);
    Reply reply = [self = shared_from_this(), replied](Response r) {
      if (replied->exchange(true)) return;
      net::post(self->stream_.get_executor(),
                [self, r = std::move(r)]() mutable { self->Write(std::move(r)); });
    };
    // The request boundary: nothing thrown by the handler reaches Asio.
    try {
      state_.handler(std::move(req), reply);
    } catch (const std::exception& e) {
      spdlog::error("http: unhandled exception in request handler: {}", e.what());
      reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
    } catch (...) {
      spdlog::error("http: unhandled non-standard exception in request handler");
      reply(Response::Error(core::ErrorCode::kInternal, "internal error"));
    }
  }

  void SendError(core::ErrorCode code, const std::string& message) {
    busy_ = true;
    keep_alive_ = false;
    version_ = 11;
    Write(Response::Error(code, message));
  }

  template <class Message>
  void SetFields(Message& m, const Response& r, bool keep_alive) {
    m.set(http::field::server, kServerName);
    m.set(http::field::content_type, r.content_type);
    for (const auto& [name, value] : r.headers) m.set(name, value);
    m.keep_alive(keep_alive);
  }

  void Write(Response r) {
    const bool keep_alive = keep_alive_ && !state_.stopping.load();
    const auto status = static_cast<http::status>(r.status);
    stream_.expires_after(state_.limits.read_timeout);
    if (!r.stream) {
      auto res = std::make_shared<http::response<http::string_body>>(status, version_);
      SetFields(*res, r, keep_alive);
      res->body() = std::move(r.body);
      res->prepare_payload();
      const bool close = res->need_eof();
      http::async_write(stream_, *res,
                        [self = shared_from_this(), res, close](beast::error_code ec, std::size_t) {
                          self->OnWrite(close, ec);
                        });
      return;
    }
    if (r.stream_poll.count() > 0 && !holds_stream_) {
      // A long-lived stream: its own cap, a small send buffer and a write
      // deadline (WriteChunk), so that a client that stops reading is dropped.
      bool admitted = false;
      {
        std::lock_guard lock(state_.mu);
        if (state_.streams < state_.limits.max_streams) {
          ++state_.streams;
          holds_stream_ = admitted = true;
        }
      }
      if (!admitted) {
        Response busy = Response::Error(
            core::ErrorCode::kTooManyStreams,
            "event stream limit of " + std::to_string(state_.limits.max_streams) + " reached");
        busy.headers.emplace_back("Retry-After", "5");
        return Write(std::move(busy));
      }
      beast::error_code bec;
      stream_.socket().set_option(net::socket_base::send_buffer_size(kStreamSendBufferBytes), bec);
    }
    auto res = std::make_shared<http::response<http::empty_body>>(status, version_);
    SetFields(*res, r, keep_alive);
    res->chunked(true);
    const bool close = res->need_eof();
    auto sr = std::make_shared<http::response_serializer<http::empty_body>>(*res);
    auto producer = std::make_shared<Producer>(std::move(r.stream));
    const auto poll = r.stream_poll;
    http::async_write_header(stream_, *sr,
                             [self = shared_from_this(), res, sr, producer, poll, close](
                                 beast::error_code ec, std::size_t) {
                               if (ec) return self->Close();
                               self->WriteChunk(producer, poll, close);
                             });
  }

  using Producer = std::function<std::optional<std::string>()>;

  // Writes the producer's next chunk. An empty chunk is "nothing yet" (it
  // would end the body if written): with a poll interval the session waits on
  // its timer and asks again, or ends the body when the server is stopping.
  void WriteChunk(std::shared_ptr<Producer> producer, std::chrono::milliseconds poll, bool close) {
    std::optional<std::string> chunk;
    try {
      do {
        if (poll.count() > 0 && state_.stopping.load()) {
          chunk.reset();
          break;
        }
        chunk = (*producer)();
      } while (chunk && chunk->empty() && poll.count() == 0);
    } catch (const std::exception& e) {
      // Headers are out: the only honest signal left is a truncated body.
      spdlog::error("http: response stream failed: {}", e.what());
      return Close();
    }
    if (chunk && chunk->empty()) {
      timer_.expires_after(poll);
      timer_.async_wait([self = shared_from_this(), producer, poll, close](beast::error_code ec) {
        // Cancelled by NotifyShutdown: WriteChunk ends the body.
        if (ec && ec != net::error::operation_aborted) return self->Close();
        self->WriteChunk(producer, poll, close);
      });
      return;
    }
    stream_.expires_after(poll.count() > 0 ? state_.limits.stream_write_timeout
                                           : state_.limits.read_timeout);
    if (!chunk) {
      ReleaseStream();
      net::async_write(stream_, http::make_chunk_last(),
                       [self = shared_from_this(), close](beast::error_code ec, std::size_t) {
                         self->OnWrite(close, ec);
                       });
      return;
    }
    auto data = std::make_shared<std::string>(std::move(*chunk));
    net::async_write(stream_, http::make_chunk(net::buffer(*data)),
                     [self = shared_from_this(), data, producer, poll, close](beast::error_code ec,
                                                                              std::size_t) {
                       if (ec) return self->Close();
                       self->WriteChunk(producer, poll, close);
                     });
  }

  // The stream's slot back to the server (its body ended).
  void ReleaseStream() {
    if (!holds_stream_) return;
    std::lock_guard lock(state_.mu);
    holds_stream_ = false;
    --state_.streams;
  }

  void OnWrite(bool close, beast::error_code ec) {
    if (ec || close) return Close();
    DoRead();
  }

  // TLS: close_notify first (so that the client can tell the end from a
  // truncation), waiting at most kTlsShutdownTimeout for the client's.
  void Close() {
    if (tls_established_ && stream_.socket().is_open()) {
      tls_established_ = false;
      stream_.expires_after(kTlsShutdownTimeout);
      stream_.tls()->async_shutdown(
          [self = shared_from_this()](beast::error_code) { self->Close(); });
      return;
    }
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
    stream_.close();
  }

  MaybeTlsStream<beast::tcp_stream> stream_;
  net::steady_timer timer_;  // a streamed response waiting for data
  ServerState& state_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  unsigned version_ = 11;
  bool keep_alive_ = true;
  bool busy_ = false;             // a request is being handled or answered
  bool tls_established_ = false;  // handshake done, no TLS shutdown begun
  std::string remote_;            // client IP address ("" unknown), as registered
  const bool reserved_;           // beyond max_connections: reserved requests only
  bool holds_stream_ = false;     // counted in state_.streams
};

struct HttpServer::Impl {
  HttpServerOptions options;
  ServerState state;
  // Destroyed before `state` (reverse declaration order): sessions whose
  // handlers die with the listener's context still find the state alive.
  std::optional<Listener> listener;

  // Admission beyond the listener's per-address cap. Up to max_connections
  // anything is served. Beyond, up to max_connections +
  // reserved_connections, a connection is accepted into the reserve: it must
  // send its request head within kReservedHeadTimeout, and only a reserved
  // request (health probes, admin calls: HttpServerOptions::reserved_request)
  // is answered; any other gets the 503. Deciding on the request rather than
  // the address keeps probes and operators working while slow or streaming
  // clients hold the general cap, and the short head deadline bounds how
  // long an attacker can squat the reserve itself.
  void OnAccept(tcp::socket socket, std::string remote) {
    const ServerLimits& l = state.limits;
    const std::size_t live = listener->live();
    if (live >= l.max_connections + l.reserved_connections) {
      return listener->Refuse(socket, RefusalReason::kMaxConnections);
    }
    auto session = std::make_shared<Session>(std::move(socket), state, live >= l.max_connections);
    listener->Register(session, std::move(remote));
    session->Start();
  }
};

HttpServer::HttpServer(HttpServerOptions options, RequestHandler handler, Metrics* metrics)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.options = std::move(options);
  m.state.handler = std::move(handler);
  m.state.limits = m.options.limits;
  m.state.metrics = metrics;
  m.state.tls = m.options.tls;
  m.state.reserved_request = m.options.reserved_request;
  m.state.trusted_proxies = m.options.trusted_proxies;
  ListenerOptions lo;
  lo.listen = m.options.listen;
  lo.io_threads = m.options.io_threads;
  lo.max_connections_per_address = m.options.limits.max_connections_per_address;
  lo.refusal = RefusedResponse();
  lo.tls = m.options.tls != nullptr;
  if (metrics != nullptr) {
    lo.connections = &metrics->live_connections;
    lo.refused = &metrics->connections_refused;
  }
  lo.name = "http";
  m.listener.emplace(std::move(lo), [&m](tcp::socket socket, std::string remote) {
    m.OnAccept(std::move(socket), std::move(remote));
  });
}

HttpServer::~HttpServer() { Shutdown(std::chrono::milliseconds(0)); }

core::Result<ListenAddress> HttpServer::Start() { return impl_->listener->Start(); }

void HttpServer::Shutdown(std::chrono::milliseconds drain) {
  impl_->state.stopping.store(true);
  impl_->listener->Shutdown(drain);
}

std::size_t HttpServer::live_connections() const { return impl_->listener->live(); }

}  // namespace servodrift::server
