// Rate limit of failed authentications per client address, shared by the
// HTTP router (bearer tokens, net/router.h) and the TCP ingest listener
// (hello tokens, ingest/ingest_server.h).
//
// A token bucket per address: `max_failures` tokens, refilled continuously at
// max_failures per `window`; every failed authentication takes one. An
// address whose bucket holds less than one token is blocked: its requests
// that present a token are answered 429 with Retry-After (the time until one
// token is back) before any token is compared, so a correct token from a
// blocked address is refused too until then. Successes cost nothing.
//
// Memory is bounded: at most `max_addresses` buckets; inserting one more
// evicts the least recently failed address (which then starts afresh).
// Thread-safe.
#pragma once

#include <chrono>
#include <cstddef>
#include <list>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>

namespace servodrift::server {

struct AuthLimiterOptions {
  int max_failures = 10;                     // burst; 0 disables the limiter
  std::chrono::milliseconds window{60'000};  // time to refill max_failures
  std::size_t max_addresses = 10'000;        // buckets kept at most
};

class AuthFailureLimiter {
 public:
  using Clock = std::chrono::steady_clock;

  explicit AuthFailureLimiter(AuthLimiterOptions options = {});

  // nullopt when `address` may try a token now; else how long until it may
  // (> 0, rounded up to whole milliseconds).
  std::optional<std::chrono::milliseconds> Blocked(std::string_view address,
                                                   Clock::time_point now = Clock::now());
  // Records one failed authentication of `address`.
  void Failure(std::string_view address, Clock::time_point now = Clock::now());

  std::size_t tracked() const;  // addresses with a bucket now
  const AuthLimiterOptions& options() const { return options_; }

 private:
  struct Bucket {
    double tokens = 0;
    Clock::time_point updated;
    std::list<std::string>::iterator lru;  // position in lru_ (front: newest)
  };
  void Refill(Bucket& b, Clock::time_point now) const;

  AuthLimiterOptions options_;
  double per_ms_ = 0;  // tokens regained per millisecond
  mutable std::mutex mu_;
  std::list<std::string> lru_;                       // guarded by mu_
  std::unordered_map<std::string, Bucket> buckets_;  // guarded by mu_
};

// "Retry-After" seconds for a wait (rounded up, ≥ 1).
long RetryAfterSeconds(std::chrono::milliseconds wait);

}  // namespace servodrift::server
