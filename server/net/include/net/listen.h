// Where and how the network servers listen: the HOST:PORT of a listener and
// the hostile-input limits of a connection, shared by the HTTP server
// (net/http_server.h), the TCP ingest listener (ingest/ingest_server.h) and
// the service's settings (app/config.h).
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/result.h"

namespace servodrift::server {

// Hostile-input limits of the network servers.
struct ServerLimits {
  std::size_t header_limit_bytes = 16 * 1024;       // request line + headers
  std::size_t body_limit_bytes = 16 * 1024 * 1024;  // request body (413 above)
  std::chrono::milliseconds read_timeout{30'000};   // per request / per write
  std::size_t max_connections = 1024;               // beyond: 503 and close
  // HTTP only: connections accepted beyond max_connections, up to
  // max_connections + reserved_connections, for /healthz, /readyz and admin
  // requests (see net/http_server.h). 0: none.
  std::size_t reserved_connections = 16;
  // Open connections from one client IP address at most (HTTP and ingest
  // count separately); beyond: refused like max_connections. 0: no limit.
  std::size_t max_connections_per_address = 128;
  // HTTP only: long-lived streamed responses (Server-Sent Events) open at
  // once; beyond: 503 "too_many_streams". 0: none allowed.
  std::size_t max_streams = 32;
  // HTTP only: a chunk of a long-lived stream not written within this time
  // (a client that stopped reading) drops the connection.
  std::chrono::milliseconds stream_write_timeout{10'000};
};

// HOST:PORT. Host is a numeric IPv4/IPv6 address or "localhost" (IPv6 in
// brackets: "[::1]:8080"); port 0..65535.
struct ListenAddress {
  std::string host;
  std::uint16_t port = 0;
};
// Error "bad_listen" naming the text.
core::Result<ListenAddress> ParseListenAddress(std::string_view text);
std::string FormatListenAddress(const ListenAddress& a);

}  // namespace servodrift::server
