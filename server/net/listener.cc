// The TCP listener of the network servers (see net/listener.h).
#include "net/listener.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <boost/asio/dispatch.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/strand.hpp>
#include <future>
#include <utility>

#include "metrics/metrics.h"

namespace servodrift::server {
namespace {

namespace net = boost::asio;
using tcp = net::ip::tcp;
using error_code = boost::system::error_code;

// How long Shutdown waits for the aborted connections to go.
constexpr auto kAbortWait = std::chrono::milliseconds(200);

// The client's IP address as text (IPv4 for an IPv4-mapped peer), "" unknown.
std::string RemoteAddress(const tcp::socket& socket) {
  error_code ec;
  const tcp::endpoint peer = socket.remote_endpoint(ec);
  if (ec) return {};
  auto a = peer.address();
  if (a.is_v6() && a.to_v6().is_v4_mapped()) {
    a = net::ip::make_address_v4(net::ip::v4_mapped, a.to_v6());
  }
  return a.to_string();
}

}  // namespace

Listener::Connection::~Connection() {
  if (listener_ != nullptr) listener_->Unregister(this);
}

Listener::Listener(ListenerOptions options, AcceptHandler on_accept)
    : options_(std::move(options)),
      on_accept_(std::move(on_accept)),
      ioc_(std::max(1, options_.io_threads)),
      acceptor_(net::make_strand(ioc_)) {}

Listener::~Listener() { Shutdown(std::chrono::milliseconds(0)); }

core::Result<ListenAddress> Listener::Start() {
  const ListenAddress& listen = options_.listen;
  error_code ec;
  const auto address =
      net::ip::make_address(listen.host == "localhost" ? "127.0.0.1" : listen.host, ec);
  const auto fail = [&](const char* what) {
    return core::Error{core::ErrorCode::kListenFailed,
                       std::string(what) + " " + FormatListenAddress(listen) + ": " + ec.message()};
  };
  if (ec) return fail("bad address");
  const tcp::endpoint endpoint(address, listen.port);
  acceptor_.open(endpoint.protocol(), ec);
  if (ec) return fail("cannot open");
  acceptor_.set_option(net::socket_base::reuse_address(true), ec);
  acceptor_.bind(endpoint, ec);
  if (ec) return fail("cannot bind");
  acceptor_.listen(net::socket_base::max_listen_connections, ec);
  if (ec) return fail("cannot listen on");
  const tcp::endpoint bound = acceptor_.local_endpoint(ec);
  if (ec) return fail("cannot read address of");
  work_.emplace(ioc_.get_executor());
  net::dispatch(acceptor_.get_executor(), [this] { DoAccept(); });
  const int n = std::max(1, options_.io_threads);
  for (int i = 0; i < n; ++i) threads_.emplace_back([this] { ioc_.run(); });
  started_ = true;
  return ListenAddress{bound.address().to_string(), bound.port()};
}

void Listener::DoAccept() {
  acceptor_.async_accept(net::make_strand(ioc_), [this](const error_code& ec, tcp::socket s) {
    OnAccept(ec, std::move(s));
  });
}

void Listener::OnAccept(const error_code& ec, tcp::socket socket) {
  if (ec == net::error::operation_aborted || !acceptor_.is_open()) return;
  if (ec) {
    // EMFILE and friends: keep accepting; the error is transient or logged.
    spdlog::warn("{}: accept failed: {}", options_.name, ec.message());
    return DoAccept();
  }
  if (stopping_.load()) return Refuse(socket, RefusalReason::kShutdown);
  std::string remote = RemoteAddress(socket);
  // The per-address cap comes first: one address cannot take the whole table.
  if (options_.max_connections_per_address > 0 &&
      from_address(remote) >= options_.max_connections_per_address) {
    Refuse(socket, RefusalReason::kMaxConnectionsPerAddress);
  } else {
    on_accept_(std::move(socket), std::move(remote));
  }
  DoAccept();
}

void Listener::Refuse(tcp::socket& socket, RefusalReason reason) const {
  if (options_.refused != nullptr) options_.refused->Inc(RefusalReasonName(reason));
  error_code ec;
  socket.non_blocking(true, ec);
  if (!options_.tls && !options_.refusal.empty()) {
    socket.write_some(net::buffer(options_.refusal), ec);
  }
  socket.shutdown(tcp::socket::shutdown_send, ec);
  socket.close(ec);
}

void Listener::Register(const std::shared_ptr<Connection>& c, std::string remote) {
  std::lock_guard lock(mu_);
  c->listener_ = this;
  ++per_address_[remote];
  c->remote_ = std::move(remote);
  connections_.emplace(c.get(), c);
  if (options_.connections != nullptr) options_.connections->Add(1);
}

void Listener::Unregister(Connection* c) {
  std::lock_guard lock(mu_);
  if (connections_.erase(c) == 0) return;
  if (auto it = per_address_.find(c->remote_); it != per_address_.end()) {
    if (--it->second == 0) per_address_.erase(it);
  }
  if (options_.connections != nullptr) options_.connections->Add(-1);
  changed_.notify_all();
}

std::size_t Listener::live() const {
  std::lock_guard lock(mu_);
  return connections_.size();
}

std::size_t Listener::from_address(const std::string& remote) const {
  std::lock_guard lock(mu_);
  const auto it = per_address_.find(remote);
  return it == per_address_.end() ? 0 : it->second;
}

std::vector<std::shared_ptr<Listener::Connection>> Listener::Connections() const {
  std::vector<std::shared_ptr<Connection>> live;
  std::lock_guard lock(mu_);
  for (const auto& [ptr, weak] : connections_) {
    if (auto c = weak.lock()) live.push_back(std::move(c));
  }
  return live;
}

void Listener::Shutdown(std::chrono::milliseconds drain) {
  std::lock_guard stop_lock(stop_mu_);
  if (stopped_) return;
  stopped_ = true;
  stopping_.store(true);
  if (started_) {
    // Stop accepting (on the acceptor's strand), then tell every connection.
    std::promise<void> closed;
    net::post(acceptor_.get_executor(), [this, &closed] {
      error_code ec;
      acceptor_.close(ec);
      closed.set_value();
    });
    closed.get_future().wait();
    for (auto& c : Connections()) c->NotifyShutdown();
    bool drained;
    {
      std::unique_lock lock(mu_);
      drained = changed_.wait_for(lock, drain, [this] { return connections_.empty(); });
      if (!drained) {
        spdlog::warn("{}: {} connection(s) still open after the drain period; dropping",
                     options_.name, connections_.size());
      }
    }
    if (!drained) {
      for (auto& c : Connections()) c->Abort();
      // Let the aborts run (bounded: they do not wait for anything).
      std::unique_lock lock(mu_);
      changed_.wait_for(lock, kAbortWait, [this] { return connections_.empty(); });
    }
  }
  work_.reset();
  ioc_.stop();
  for (std::thread& t : threads_) t.join();
  threads_.clear();
}

}  // namespace servodrift::server
