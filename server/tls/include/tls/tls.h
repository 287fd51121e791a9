// Built-in TLS (OpenSSL 3 through Boost.Asio SSL) for the HTTP server, the
// TCP ingest listener and the `feed` client.
//
// Policy, the same on both sides: TLS 1.2 or newer, OpenSSL's default cipher
// suites and groups, no compression, no renegotiation. A server presents one
// certificate chain; a client always verifies the server (against a CA file
// or the system trust store) and its name. There is no "insecure" mode.
//
// A TlsContext is made once at start-up and shared by every connection:
// OpenSSL allows SSL objects to be created from one SSL_CTX on several
// threads at once. It must outlive the connections (servers and the feed keep
// a shared_ptr).
#pragma once

#include <openssl/ssl.h>

#include <boost/asio/ssl/context.hpp>
#include <boost/asio/ssl/stream.hpp>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "core/result.h"

namespace servodrift::server {

class TlsContext {
 public:
  explicit TlsContext(boost::asio::ssl::context::method method) : ctx_(method) {}
  boost::asio::ssl::context& native() { return ctx_; }

 private:
  boost::asio::ssl::context ctx_;
};

// Server side: `cert_file` is the PEM certificate chain (leaf first, then any
// intermediates), `key_file` its PEM private key (unencrypted: there is no one
// to type a passphrase). Both are read now; the key must match the
// certificate. Error "tls_config" naming the file and OpenSSL's reason.
core::Result<std::shared_ptr<TlsContext>> MakeServerTlsContext(const std::string& cert_file,
                                                               const std::string& key_file);

// Client side: peers are verified against the PEM CA bundle `ca_file`, or the
// system trust store (OpenSSL's default paths) when it is empty. Error
// "tls_config" when the file cannot be loaded.
core::Result<std::shared_ptr<TlsContext>> MakeClientTlsContext(const std::string& ca_file);

// For a client connection before its handshake: the server certificate must
// name `host` — a DNS name (checked against subjectAltName DNS entries, sent
// as SNI) or a numeric IPv4/IPv6 address (checked against subjectAltName IP
// entries; no SNI, as RFC 6066 forbids literals there). nullopt on success,
// else Error "tls_config".
std::optional<core::Error> SetTlsPeerName(SSL* ssl, const std::string& host);

// The reason of a failed client handshake: the certificate verification
// result when that is what failed ("certificate verify failed: self-signed
// certificate"), else the first OpenSSL error or `fallback`.
std::string DescribeTlsFailure(const SSL* ssl, const std::string& fallback);

// A stream that is either plain `NextLayer` or TLS over it, chosen at
// construction — so that one session class serves both kinds of listener.
// It is an Asio AsyncReadStream and AsyncWriteStream (usable with
// beast::http::async_read / async_write and net::async_write); the handshake
// and the TLS shutdown are done on tls(). Same thread rules as the wrapped
// stream (one strand).
template <class NextLayer>
class MaybeTlsStream {
 public:
  using next_layer_type = NextLayer;
  using executor_type = typename NextLayer::executor_type;
  using tls_stream_type = boost::asio::ssl::stream<NextLayer>;

  // TLS when `ctx` is not null. `arg` constructs the NextLayer (a socket).
  template <class Arg>
  MaybeTlsStream(Arg&& arg, TlsContext* ctx) {
    if (ctx != nullptr) {
      tls_.emplace(std::forward<Arg>(arg), ctx->native());
    } else {
      plain_.emplace(std::forward<Arg>(arg));
    }
  }

  bool is_tls() const { return tls_.has_value(); }
  tls_stream_type* tls() { return tls_ ? &*tls_ : nullptr; }
  NextLayer& next_layer() { return tls_ ? tls_->next_layer() : *plain_; }
  executor_type get_executor() { return next_layer().get_executor(); }

  // Forwarded to a beast::tcp_stream next layer (instantiated only if used).
  template <class Duration>
  void expires_after(Duration d) {
    next_layer().expires_after(d);
  }
  void cancel() { next_layer().cancel(); }
  void close() { next_layer().close(); }
  auto& socket() { return next_layer().socket(); }

  template <class MutableBufferSequence, class ReadToken>
  auto async_read_some(const MutableBufferSequence& buffers, ReadToken&& token) {
    return boost::asio::async_initiate<ReadToken, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const MutableBufferSequence& b) {
          if (tls_) {
            tls_->async_read_some(b, std::move(handler));
          } else {
            plain_->async_read_some(b, std::move(handler));
          }
        },
        token, buffers);
  }

  template <class ConstBufferSequence, class WriteToken>
  auto async_write_some(const ConstBufferSequence& buffers, WriteToken&& token) {
    return boost::asio::async_initiate<WriteToken, void(boost::system::error_code, std::size_t)>(
        [this](auto handler, const ConstBufferSequence& b) {
          if (tls_) {
            tls_->async_write_some(b, std::move(handler));
          } else {
            plain_->async_write_some(b, std::move(handler));
          }
        },
        token, buffers);
  }

 private:
  std::optional<NextLayer> plain_;
  std::optional<tls_stream_type> tls_;
};

}  // namespace servodrift::server
