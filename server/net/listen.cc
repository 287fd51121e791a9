// Listen addresses (see net/listen.h).
#include "net/listen.h"

#include <charconv>
#include <system_error>

namespace servodrift::server {

core::Result<ListenAddress> ParseListenAddress(std::string_view text) {
  const auto bad = [&](const std::string& why) {
    return core::Error{core::ErrorCode::kBadListen,
                       "bad listen address '" + std::string(text) + "': " + why};
  };
  ListenAddress a;
  std::string_view port;
  if (!text.empty() && text.front() == '[') {
    const std::size_t close = text.find(']');
    if (close == std::string_view::npos || close + 1 >= text.size() || text[close + 1] != ':') {
      return bad("expected [IPV6]:PORT");
    }
    a.host = std::string(text.substr(1, close - 1));
    port = text.substr(close + 2);
  } else {
    const std::size_t colon = text.rfind(':');
    if (colon == std::string_view::npos) return bad("expected HOST:PORT");
    a.host = std::string(text.substr(0, colon));
    if (a.host.find(':') != std::string::npos) return bad("IPv6 hosts go in brackets");
    port = text.substr(colon + 1);
  }
  if (a.host.empty()) return bad("empty host");
  unsigned p = 0;
  const char* end = port.data() + port.size();
  const auto [ptr, ec] = std::from_chars(port.data(), end, p);
  if (ec != std::errc() || ptr != end || p > 65535) return bad("port must be 0..65535");
  a.port = static_cast<std::uint16_t>(p);
  return a;
}

std::string FormatListenAddress(const ListenAddress& a) {
  const bool v6 = a.host.find(':') != std::string::npos;
  return (v6 ? "[" + a.host + "]" : a.host) + ":" + std::to_string(a.port);
}

}  // namespace servodrift::server
