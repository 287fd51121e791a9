// A blocking loopback HTTP/1.1 client for tests: raw requests in, parsed
// responses (Content-Length or chunked) out, every read under a deadline.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cctype>
#include <chrono>
#include <cstdint>
#include <optional>
#include <string>

namespace servodrift::test_support {

class HttpClient {
 public:
  // `from`: the local IPv4 address to connect from ("127.0.0.2": another
  // client address on loopback); null: the kernel's choice.
  explicit HttpClient(std::uint16_t port, const char* from = nullptr) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    if (from != nullptr) {
      sockaddr_in local{};
      local.sin_family = AF_INET;
      ::inet_pton(AF_INET, from, &local.sin_addr);
      ::bind(fd_, reinterpret_cast<sockaddr*>(&local), sizeof local);
    }
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    connected_ = ::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
  }
  ~HttpClient() {
    if (fd_ >= 0) ::close(fd_);
  }
  HttpClient(const HttpClient&) = delete;
  HttpClient& operator=(const HttpClient&) = delete;

  bool connected() const { return connected_; }

  bool Send(const std::string& s) {
    return ::send(fd_, s.data(), s.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(s.size());
  }

  // Reads more bytes into the buffer; false on EOF/error/timeout.
  bool Fill(std::chrono::milliseconds timeout) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return false;
    char tmp[65536];
    const ssize_t n = ::recv(fd_, tmp, sizeof tmp, 0);
    if (n <= 0) return false;
    buf_.append(tmp, static_cast<std::size_t>(n));
    return true;
  }

  // Everything received until the server closed the connection (EOF or
  // reset), including bytes already buffered; nullopt if it did not close
  // within `timeout`.
  std::optional<std::string> ReadUntilClosed(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    std::string got = std::move(buf_);
    buf_.clear();
    while (std::chrono::steady_clock::now() < end) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      char tmp[4096];
      const ssize_t n = ::recv(fd_, tmp, sizeof tmp, 0);
      if (n <= 0) return got;
      got.append(tmp, static_cast<std::size_t>(n));
    }
    return std::nullopt;
  }

  // True when the server closed the connection (EOF) within `timeout`.
  bool ClosedWithin(std::chrono::milliseconds timeout) {
    return ReadUntilClosed(timeout).has_value();
  }

  // Reads until the bytes received so far contain `needle` (for a stream
  // such as Server-Sent Events); false on EOF/error or after `timeout`.
  bool ReadUntil(const std::string& needle, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (buf_.find(needle) == std::string::npos) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          end - std::chrono::steady_clock::now());
      if (left.count() <= 0 || !Fill(left)) return false;
    }
    return true;
  }
  // Everything received and not yet consumed by Read().
  const std::string& buffered() const { return buf_; }

  struct Reply {
    int status = 0;
    std::string head;
    std::string body;
  };

  // Reads one response (Content-Length or chunked); nullopt on timeout/EOF.
  std::optional<Reply> Read(std::chrono::milliseconds timeout = std::chrono::seconds(5)) {
    std::size_t end;
    while ((end = buf_.find("\r\n\r\n")) == std::string::npos) {
      if (!Fill(timeout)) return std::nullopt;
    }
    Reply r;
    r.head = buf_.substr(0, end + 4);
    buf_.erase(0, end + 4);
    r.status = std::stoi(r.head.substr(9, 3));
    std::string lower = r.head;
    for (char& c : lower) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    const std::size_t cl = lower.find("content-length:");
    if (cl != std::string::npos) {
      const std::size_t n = std::stoul(lower.substr(cl + 15));
      while (buf_.size() < n) {
        if (!Fill(timeout)) return std::nullopt;
      }
      r.body = buf_.substr(0, n);
      buf_.erase(0, n);
    } else if (lower.find("transfer-encoding: chunked") != std::string::npos) {
      for (;;) {
        std::size_t eol;
        while ((eol = buf_.find("\r\n")) == std::string::npos) {
          if (!Fill(timeout)) return std::nullopt;
        }
        const std::size_t n = std::stoul(buf_.substr(0, eol), nullptr, 16);
        while (buf_.size() < eol + 2 + n + 2) {
          if (!Fill(timeout)) return std::nullopt;
        }
        r.body += buf_.substr(eol + 2, n);
        buf_.erase(0, eol + 2 + n + 2);
        if (n == 0) break;
      }
    }
    return r;
  }

 private:
  int fd_ = -1;
  bool connected_ = false;
  std::string buf_;
};

// The text of a request: `method path`, optional bearer token and body.
inline std::string HttpRequest(const std::string& method, const std::string& path,
                               const std::string& token = "", const std::string& body = "",
                               const std::string& content_type = "application/json") {
  std::string r = method + " " + path + " HTTP/1.1\r\nHost: x\r\n";
  if (!token.empty()) r += "Authorization: Bearer " + token + "\r\n";
  if (!body.empty() || method == "POST") {
    r += "Content-Type: " + content_type + "\r\n";
    r += "Content-Length: " + std::to_string(body.size()) + "\r\n";
  }
  return r + "\r\n" + body;
}

// One request on a fresh connection; nullopt if the server cannot be reached
// or does not answer within `timeout`.
inline std::optional<HttpClient::Reply> Fetch(
    std::uint16_t port, const std::string& method, const std::string& path,
    const std::string& token = "", const std::string& body = "",
    const std::string& content_type = "application/json",
    std::chrono::milliseconds timeout = std::chrono::seconds(30)) {
  HttpClient c(port);
  if (!c.connected() || !c.Send(HttpRequest(method, path, token, body, content_type))) {
    return std::nullopt;
  }
  return c.Read(timeout);
}

}  // namespace servodrift::test_support
