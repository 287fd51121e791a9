// The listener of both network servers (net/listener.h) on loopback with a
// minimal session: binding (port 0, a port in use, a bad host), the
// per-address cap and its refusal, the connection register and its gauge,
// refusals from the accept handler, and the graceful stop (notify, drain,
// abort).
#include "net/listener.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <boost/asio/post.hpp>
#include <chrono>
#include <functional>
#include <memory>
#include <set>
#include <string>
#include <thread>

#include "metrics/metrics.h"

namespace servodrift::server {
namespace {

using namespace std::chrono_literals;
using tcp = boost::asio::ip::tcp;

// A blocking loopback client.
class Client {
 public:
  explicit Client(std::uint16_t port) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  ~Client() { ::close(fd_); }
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;
  bool connected() const { return connected_; }

  // Everything the server sends until it closes (or `timeout`); nullopt on
  // timeout.
  std::optional<std::string> ReadUntilClosed(std::chrono::milliseconds timeout) {
    std::string got;
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < end) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      std::array<char, 4096> buf{};
      const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
      if (n <= 0) return got;
      got.append(buf.data(), static_cast<std::size_t>(n));
    }
    return std::nullopt;
  }

 private:
  int fd_ = -1;
  bool connected_ = false;
};

bool WaitFor(const std::function<bool()>& done, std::chrono::milliseconds limit = 5s) {
  const auto end = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < end) {
    if (done()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return done();
}

// Holds its socket with a read outstanding (which keeps it alive) until the
// client closes or the session closes the socket. `obeys`: closes on
// NotifyShutdown; else only on Abort.
class Held : public Listener::Connection, public std::enable_shared_from_this<Held> {
 public:
  Held(tcp::socket socket, bool obeys, std::atomic<int>& notified, std::atomic<int>& aborted)
      : socket_(std::move(socket)), obeys_(obeys), notified_(notified), aborted_(aborted) {}

  void Begin() {
    socket_.async_read_some(
        boost::asio::buffer(buf_),
        [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) {
          if (!ec) self->Begin();
        });
  }
  void NotifyShutdown() override {
    ++notified_;
    if (obeys_) Close();
  }
  void Abort() override {
    ++aborted_;
    Close();
  }

 private:
  void Close() {
    boost::asio::post(socket_.get_executor(), [self = shared_from_this()] {
      boost::system::error_code ec;
      self->socket_.close(ec);
    });
  }

  tcp::socket socket_;
  const bool obeys_;
  std::atomic<int>& notified_;
  std::atomic<int>& aborted_;
  std::array<char, 256> buf_{};
};

class ListenerTest : public ::testing::Test {
 protected:
  // A listener whose sessions are Held; `refuse_all`: the accept handler
  // refuses every connection instead.
  void Make(std::size_t per_address, bool obeys = true, bool refuse_all = false) {
    ListenerOptions o;
    o.listen = {"127.0.0.1", 0};
    o.max_connections_per_address = per_address;
    o.refusal = "go away\n";
    o.connections = &connections_;
    o.refused = &refused_;
    o.name = "test";
    listener_ = std::make_unique<Listener>(
        o, [this, obeys, refuse_all](tcp::socket socket, std::string remote) {
          remotes_seen_ = remote;
          if (refuse_all) return listener_->Refuse(socket, RefusalReason::kMaxConnections);
          auto c = std::make_shared<Held>(std::move(socket), obeys, notified_, aborted_);
          listener_->Register(c, std::move(remote));
          c->Begin();
        });
    auto bound = listener_->Start();
    ASSERT_TRUE(bound) << bound.error().message;
    EXPECT_EQ(bound->host, "127.0.0.1");
    ASSERT_NE(bound->port, 0) << "port 0 binds a free port and reports it";
    port_ = bound->port;
  }

  Gauge connections_;
  ReasonCounter refused_;
  std::atomic<int> notified_{0};
  std::atomic<int> aborted_{0};
  std::string remotes_seen_;
  std::unique_ptr<Listener> listener_;
  std::uint16_t port_ = 0;
};

TEST_F(ListenerTest, BindsPortZeroAndRefusesAPortInUseOrABadHost) {
  ASSERT_NO_FATAL_FAILURE(Make(0));
  ListenerOptions same;
  same.listen = {"127.0.0.1", port_};
  Listener second(same, [](tcp::socket, std::string) {});
  auto r = second.Start();
  ASSERT_FALSE(r);
  EXPECT_EQ(r.error().code, servodrift::core::ErrorCode::kListenFailed);
  EXPECT_NE(r.error().message.find("cannot bind 127.0.0.1:" + std::to_string(port_)),
            std::string::npos)
      << r.error().message;

  ListenerOptions bad;
  bad.listen = {"not-an-address", 0};
  Listener third(bad, [](tcp::socket, std::string) {});
  auto b = third.Start();
  ASSERT_FALSE(b);
  EXPECT_EQ(b.error().code, servodrift::core::ErrorCode::kListenFailed);
  EXPECT_EQ(b.error().message.rfind("bad address", 0), 0u) << b.error().message;
}

TEST_F(ListenerTest, RegistersConnectionsUntilTheyGo) {
  ASSERT_NO_FATAL_FAILURE(Make(0));
  {
    Client a(port_), b(port_);
    ASSERT_TRUE(a.connected() && b.connected());
    ASSERT_TRUE(WaitFor([&] { return listener_->live() == 2; }));
    EXPECT_EQ(listener_->from_address("127.0.0.1"), 2u);
    EXPECT_EQ(connections_.value(), 2);
    EXPECT_EQ(remotes_seen_, "127.0.0.1");
    EXPECT_EQ(listener_->Connections().size(), 2u);
  }
  // The clients closed: the sessions end and leave the register.
  EXPECT_TRUE(WaitFor([&] { return listener_->live() == 0; }));
  EXPECT_EQ(listener_->from_address("127.0.0.1"), 0u);
  EXPECT_EQ(connections_.value(), 0);
  EXPECT_EQ(refused_.value(), 0u);
}

TEST_F(ListenerTest, PerAddressCapRefusesWithTheRefusalText) {
  ASSERT_NO_FATAL_FAILURE(Make(2));
  Client a(port_), b(port_);
  ASSERT_TRUE(WaitFor([&] { return listener_->live() == 2; }));
  Client c(port_);
  ASSERT_TRUE(c.connected());
  EXPECT_EQ(c.ReadUntilClosed(2s), "go away\n");
  EXPECT_EQ(refused_.value(), 1u);
  EXPECT_EQ(refused_.value("max_connections_per_address"), 1u) << "counted under its reason";
  EXPECT_EQ(listener_->live(), 2u) << "the refused connection is never registered";
}

TEST_F(ListenerTest, AcceptHandlerMayRefuse) {
  ASSERT_NO_FATAL_FAILURE(Make(0, true, /*refuse_all=*/true));
  Client c(port_);
  EXPECT_EQ(c.ReadUntilClosed(2s), "go away\n");
  EXPECT_EQ(refused_.value(), 1u);
  EXPECT_EQ(refused_.value("max_connections"), 1u) << "the handler's reason, not the listener's";
  EXPECT_EQ(refused_.value("max_connections_per_address"), 0u);
  EXPECT_EQ(listener_->live(), 0u);
}

TEST(RefusalReasonTest, EveryReasonHasItsOwnLabel) {
  const RefusalReason all[] = {RefusalReason::kMaxConnectionsPerAddress,
                               RefusalReason::kMaxConnections,
                               RefusalReason::kReservedOnly,
                               RefusalReason::kMaxPendingHellos,
                               RefusalReason::kEvicted,
                               RefusalReason::kShutdown};
  std::set<std::string_view> names;
  for (RefusalReason r : all) {
    const std::string_view n = RefusalReasonName(r);
    EXPECT_NE(n, "unknown");
    EXPECT_EQ(n.find_first_not_of("abcdefghijklmnopqrstuvwxyz_"), std::string_view::npos) << n;
    names.insert(n);
  }
  EXPECT_EQ(names.size(), std::size(all)) << "a fixed set of distinct label values";
}

TEST_F(ListenerTest, ShutdownNotifiesAndDrains) {
  ASSERT_NO_FATAL_FAILURE(Make(0, /*obeys=*/true));
  Client a(port_), b(port_);
  ASSERT_TRUE(WaitFor([&] { return listener_->live() == 2; }));
  const auto t0 = std::chrono::steady_clock::now();
  listener_->Shutdown(5s);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s) << "drained, not timed out";
  EXPECT_EQ(notified_.load(), 2);
  EXPECT_EQ(aborted_.load(), 0);
  EXPECT_EQ(listener_->live(), 0u);
  EXPECT_TRUE(a.ReadUntilClosed(1s));
  // No more accepting.
  Client late(port_);
  EXPECT_FALSE(late.connected());
  listener_->Shutdown(0ms);  // idempotent
}

TEST_F(ListenerTest, ShutdownAbortsWhatDoesNotDrain) {
  ASSERT_NO_FATAL_FAILURE(Make(0, /*obeys=*/false));
  Client a(port_);
  ASSERT_TRUE(WaitFor([&] { return listener_->live() == 1; }));
  const auto t0 = std::chrono::steady_clock::now();
  listener_->Shutdown(300ms);
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, 300ms) << "waited for the drain";
  EXPECT_LT(took, 2s);
  EXPECT_EQ(notified_.load(), 1);
  EXPECT_EQ(aborted_.load(), 1);
  EXPECT_EQ(listener_->live(), 0u);
  EXPECT_TRUE(a.ReadUntilClosed(1s));
}

}  // namespace
}  // namespace servodrift::server
