// TLS contexts (see tls/tls.h).
#include "tls/tls.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <openssl/err.h>
#include <openssl/x509.h>
#include <openssl/x509_vfy.h>
#include <openssl/x509v3.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

namespace servodrift::server {
namespace {

namespace ssl = boost::asio::ssl;

// The reason of the first error in OpenSSL's queue ("no start line (PEM
// routines)"), which is the most specific one; clears the queue.
std::string OpenSslReason(const std::string& fallback) {
  const unsigned long first = ERR_get_error();
  ERR_clear_error();
  if (first == 0) return fallback;
  const char* reason = ERR_reason_error_string(first);
  const char* lib = ERR_lib_error_string(first);
  std::string out = reason != nullptr ? reason : "error " + std::to_string(first);
  if (lib != nullptr) out += std::string(" (") + lib + ")";
  return out;
}

core::Error ConfigError(const std::string& what) {
  return core::Error{core::ErrorCode::kTlsConfig,
                     what + ": " + OpenSslReason("unknown OpenSSL error")};
}

// A file OpenSSL is about to read, checked first so that a missing or
// unreadable file gets the system's reason rather than "system lib".
std::optional<core::Error> CheckReadable(const std::string& path, const char* what) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    return core::Error{core::ErrorCode::kTlsConfig, std::string("cannot read the ") + what + " '" +
                                                        path + "': " + std::strerror(errno)};
  }
  std::fclose(f);
  return std::nullopt;
}

// Never prompts for a passphrase: an encrypted key fails to load instead.
extern "C" int NoPassphrase(char*, int, int, void*) { return 0; }

void ApplyPolicy(SSL_CTX* c) {
  SSL_CTX_set_min_proto_version(c, TLS1_2_VERSION);
  SSL_CTX_set_options(c, SSL_OP_NO_COMPRESSION | SSL_OP_NO_RENEGOTIATION);
  SSL_CTX_set_default_passwd_cb(c, NoPassphrase);
}

}  // namespace

core::Result<std::shared_ptr<TlsContext>> MakeServerTlsContext(const std::string& cert_file,
                                                               const std::string& key_file) {
  ERR_clear_error();
  auto ctx = std::make_shared<TlsContext>(ssl::context::tls_server);
  SSL_CTX* c = ctx->native().native_handle();
  ApplyPolicy(c);
  if (auto e = CheckReadable(cert_file, "TLS certificate")) return *e;
  if (SSL_CTX_use_certificate_chain_file(c, cert_file.c_str()) != 1) {
    return ConfigError("cannot load the TLS certificate '" + cert_file + "'");
  }
  if (auto e = CheckReadable(key_file, "TLS private key")) return *e;
  if (SSL_CTX_use_PrivateKey_file(c, key_file.c_str(), SSL_FILETYPE_PEM) != 1) {
    const int reason = ERR_GET_REASON(ERR_peek_error());
    if (reason == X509_R_KEY_VALUES_MISMATCH || reason == X509_R_KEY_TYPE_MISMATCH) {
      return ConfigError("the TLS private key '" + key_file + "' does not match the certificate '" +
                         cert_file + "'");
    }
    return ConfigError("cannot load the TLS private key '" + key_file + "'");
  }
  if (SSL_CTX_check_private_key(c) != 1) {
    return ConfigError("the TLS private key '" + key_file + "' does not match the certificate '" +
                       cert_file + "'");
  }
  return ctx;
}

core::Result<std::shared_ptr<TlsContext>> MakeClientTlsContext(const std::string& ca_file) {
  ERR_clear_error();
  auto ctx = std::make_shared<TlsContext>(ssl::context::tls_client);
  SSL_CTX* c = ctx->native().native_handle();
  ApplyPolicy(c);
  SSL_CTX_set_verify(c, SSL_VERIFY_PEER, nullptr);
  if (ca_file.empty()) {
    if (SSL_CTX_set_default_verify_paths(c) != 1) {
      return ConfigError("cannot load the system trust store");
    }
    return ctx;
  }
  if (auto e = CheckReadable(ca_file, "CA file")) return *e;
  if (SSL_CTX_load_verify_locations(c, ca_file.c_str(), nullptr) != 1) {
    return ConfigError("cannot load the CA file '" + ca_file + "'");
  }
  return ctx;
}

std::optional<core::Error> SetTlsPeerName(SSL* ssl, const std::string& host) {
  ERR_clear_error();
  unsigned char addr[sizeof(in6_addr)];
  const bool numeric = ::inet_pton(AF_INET, host.c_str(), addr) == 1 ||
                       ::inet_pton(AF_INET6, host.c_str(), addr) == 1;
  if (numeric) {
    if (X509_VERIFY_PARAM_set1_ip_asc(SSL_get0_param(ssl), host.c_str()) != 1) {
      return ConfigError("cannot verify the IP address '" + host + "'");
    }
    return std::nullopt;
  }
  SSL_set_hostflags(ssl, X509_CHECK_FLAG_NO_PARTIAL_WILDCARDS);
  // SSL_set_tlsext_host_name, without the macro's C cast.
  if (SSL_ctrl(ssl, SSL_CTRL_SET_TLSEXT_HOSTNAME, TLSEXT_NAMETYPE_host_name,
               const_cast<char*>(host.c_str())) != 1 ||
      SSL_set1_host(ssl, host.c_str()) != 1) {
    return ConfigError("cannot verify the host name '" + host + "'");
  }
  return std::nullopt;
}

std::string DescribeTlsFailure(const SSL* ssl, const std::string& fallback) {
  if (ssl == nullptr) return OpenSslReason(fallback);
  const long verify = SSL_get_verify_result(ssl);
  if (verify != X509_V_OK) {
    ERR_clear_error();
    return std::string("certificate verify failed: ") + X509_verify_cert_error_string(verify);
  }
  return OpenSslReason(fallback);
}

}  // namespace servodrift::server
