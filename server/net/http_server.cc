// Beast HTTP/1.1 server (see net/http_server.h). Structure after Beast's
// advanced_server example: a listener owning the acceptor, a session per
// connection kept alive by its pending operation (shared_from_this), a strand
// per connection. Unlike the example it drains on shutdown.
#include "net/http_server.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <cctype>
#include <climits>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <future>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "metrics/metrics.h"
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

// The client's IP address as text, or "" when unknown.
std::string RemoteAddress(const tcp::socket& socket) {
  boost::system::error_code ec;
  const tcp::endpoint peer = socket.remote_endpoint(ec);
  if (ec) return {};
  auto a = peer.address();
  if (a.is_v6() && a.to_v6().is_v4_mapped()) {
    a = net::ip::make_address_v4(net::ip::v4_mapped, a.to_v6());
  }
  return a.to_string();
}

}  // namespace

class Session;

// Everything a session needs from the server. Declared before the
// io_context in Impl so that it outlives the handlers the context destroys.
struct ServerState {
  RequestHandler handler;
  ServerLimits limits;
  Metrics* metrics = nullptr;
  std::shared_ptr<TlsContext> tls;                       // null: plain HTTP
  std::function<bool(const Request&)> reserved_request;  // see HttpServerOptions
  std::vector<std::string> trusted_proxies;              // see HttpServerOptions
  std::atomic<bool> stopping{false};
  mutable std::mutex mu;
  std::condition_variable all_closed;
  std::unordered_map<Session*, std::weak_ptr<Session>> sessions;  // guarded by mu
  std::unordered_map<std::string, std::size_t> per_address;       // guarded by mu
  std::size_t streams = 0;                                        // guarded by mu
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

class Session : public std::enable_shared_from_this<Session> {
 public:
  // `reserved`: accepted beyond max_connections, serves one reserved request
  // (HttpServerOptions::reserved_request) and nothing else.
  Session(tcp::socket&& socket, ServerState& state, std::string remote, bool reserved)
      : stream_(std::move(socket), state.tls.get()),
        timer_(stream_.get_executor()),
        state_(state),
        remote_(std::move(remote)),
        reserved_(reserved) {}

  ~Session() {
    std::lock_guard lock(state_.mu);
    state_.sessions.erase(this);
    if (holds_stream_) --state_.streams;
    if (auto it = state_.per_address.find(remote_); it != state_.per_address.end()) {
      if (--it->second == 0) state_.per_address.erase(it);
    }
    if (state_.metrics != nullptr) state_.metrics->live_connections.Add(-1);
    if (state_.sessions.empty()) state_.all_closed.notify_all();
  }

  // Registers the session and starts reading on its strand.
  void Start() {
    {
      std::lock_guard lock(state_.mu);
      state_.sessions.emplace(this, weak_from_this());
      ++state_.per_address[remote_];
      if (state_.metrics != nullptr) state_.metrics->live_connections.Add(1);
    }
    net::dispatch(stream_.get_executor(),
                  beast::bind_front_handler(&Session::DoHandshake, shared_from_this()));
  }

  // Shutdown: an idle connection (waiting for a request) is closed; a busy
  // one closes after its answer. Called on any thread.
  void NotifyShutdown() {
    net::post(stream_.get_executor(), [self = shared_from_this()] {
      if (!self->busy_) self->stream_.cancel();
      self->timer_.cancel();  // a waiting stream ends its body (WriteChunk sees stopping)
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
        if (state_.metrics != nullptr) state_.metrics->connections_refused.Inc();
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
  std::string remote_;            // client IP address ("" unknown)
  const bool reserved_;           // beyond max_connections: reserved requests only
  bool holds_stream_ = false;     // counted in state_.streams
};

struct HttpServer::Impl {
  HttpServerOptions options;
  ServerState state;
  std::mutex stop_mu;  // serialises Shutdown
  bool started = false;
  bool stopped = false;
  // Destroyed before `state` (reverse declaration order): sessions whose
  // handlers die with the context still find the state alive.
  net::io_context ioc;
  std::optional<net::executor_work_guard<net::io_context::executor_type>> work;
  tcp::acceptor acceptor{net::make_strand(ioc)};
  std::vector<std::thread> threads;

  explicit Impl(int threads_hint) : ioc(std::max(1, threads_hint)) {}

  void DoAccept() {
    acceptor.async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket s) {
      OnAccept(ec, std::move(s));
    });
  }

  void OnAccept(beast::error_code ec, tcp::socket socket) {
    if (ec == net::error::operation_aborted || !acceptor.is_open()) return;
    if (!ec) {
      if (state.stopping.load()) return;  // socket closes here
      // Admission. Up to max_connections anything is served. Beyond, up to
      // max_connections + reserved_connections, a connection is accepted
      // into the reserve: it must send its request head within
      // kReservedHeadTimeout, and only a reserved request (health probes,
      // admin calls: HttpServerOptions::reserved_request) is answered; any
      // other gets the 503. Deciding on the request rather than the address
      // keeps probes and operators working while slow or streaming clients
      // hold the general cap, and the short head deadline bounds how long an
      // attacker can squat the reserve itself. The per-address cap comes
      // first: one address cannot take the whole table.
      std::string remote = RemoteAddress(socket);
      std::size_t live, from_address = 0;
      {
        std::lock_guard lock(state.mu);
        live = state.sessions.size();
        if (auto it = state.per_address.find(remote); it != state.per_address.end()) {
          from_address = it->second;
        }
      }
      const ServerLimits& l = state.limits;
      const bool address_full =
          l.max_connections_per_address > 0 && from_address >= l.max_connections_per_address;
      const bool reserved = live >= l.max_connections;
      if (address_full || live >= l.max_connections + l.reserved_connections) {
        if (state.metrics != nullptr) state.metrics->connections_refused.Inc();
        beast::error_code wec;
        socket.non_blocking(true, wec);
        // Over TLS the plain 503 would be noise: the connection just closes.
        if (!state.tls) socket.write_some(net::buffer(RefusedResponse()), wec);
        socket.shutdown(tcp::socket::shutdown_both, wec);
        socket.close(wec);
      } else {
        std::make_shared<Session>(std::move(socket), state, std::move(remote), reserved)->Start();
      }
    } else {
      // EMFILE and friends: keep accepting; the error is transient or logged.
      spdlog::warn("http: accept failed: {}", ec.message());
    }
    DoAccept();
  }
};

HttpServer::HttpServer(HttpServerOptions options, RequestHandler handler, Metrics* metrics)
    : impl_(std::make_unique<Impl>(options.io_threads)) {
  impl_->options = std::move(options);
  impl_->state.handler = std::move(handler);
  impl_->state.limits = impl_->options.limits;
  impl_->state.metrics = metrics;
  impl_->state.tls = impl_->options.tls;
  impl_->state.reserved_request = impl_->options.reserved_request;
  impl_->state.trusted_proxies = impl_->options.trusted_proxies;
}

HttpServer::~HttpServer() { Shutdown(std::chrono::milliseconds(0)); }

core::Result<ListenAddress> HttpServer::Start() {
  Impl& m = *impl_;
  beast::error_code ec;
  const auto address = net::ip::make_address(
      m.options.listen.host == "localhost" ? "127.0.0.1" : m.options.listen.host, ec);
  const auto fail = [&](const char* what) {
    return core::Error{
        core::ErrorCode::kListenFailed,
        std::string(what) + " " + FormatListenAddress(m.options.listen) + ": " + ec.message()};
  };
  if (ec) return fail("bad address");
  const tcp::endpoint endpoint(address, m.options.listen.port);
  m.acceptor.open(endpoint.protocol(), ec);
  if (ec) return fail("cannot open");
  m.acceptor.set_option(net::socket_base::reuse_address(true), ec);
  m.acceptor.bind(endpoint, ec);
  if (ec) return fail("cannot bind");
  m.acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) return fail("cannot listen on");
  const tcp::endpoint bound = m.acceptor.local_endpoint(ec);
  if (ec) return fail("cannot read address of");
  m.work.emplace(m.ioc.get_executor());
  net::dispatch(m.acceptor.get_executor(), [&m] { m.DoAccept(); });
  const int n = std::max(1, m.options.io_threads);
  for (int i = 0; i < n; ++i) m.threads.emplace_back([&m] { m.ioc.run(); });
  m.started = true;
  return ListenAddress{bound.address().to_string(), bound.port()};
}

void HttpServer::Shutdown(std::chrono::milliseconds drain) {
  Impl& m = *impl_;
  std::lock_guard stop_lock(m.stop_mu);
  if (m.stopped) return;
  m.stopped = true;
  m.state.stopping.store(true);
  if (m.started) {
    // Stop accepting (on the acceptor's strand), then wake idle sessions.
    std::promise<void> closed;
    net::post(m.acceptor.get_executor(), [&m, &closed] {
      beast::error_code ec;
      m.acceptor.close(ec);
      closed.set_value();
    });
    closed.get_future().wait();
    std::vector<std::shared_ptr<Session>> live;
    {
      std::lock_guard lock(m.state.mu);
      for (auto& [ptr, weak] : m.state.sessions) {
        if (auto s = weak.lock()) live.push_back(std::move(s));
      }
    }
    for (auto& s : live) s->NotifyShutdown();
    live.clear();  // the sessions' own operations keep them alive
    std::unique_lock lock(m.state.mu);
    m.state.all_closed.wait_for(lock, drain, [&m] { return m.state.sessions.empty(); });
    if (!m.state.sessions.empty()) {
      spdlog::warn("http: {} connection(s) still open after the drain period; dropping",
                   m.state.sessions.size());
    }
  }
  m.work.reset();
  m.ioc.stop();
  for (std::thread& t : m.threads) t.join();
  m.threads.clear();
}

std::size_t HttpServer::live_connections() const {
  std::lock_guard lock(impl_->state.mu);
  return impl_->state.sessions.size();
}

}  // namespace servodrift::server
