// Failed-authentication rate limit (see net/auth_limiter.h).
#include "net/auth_limiter.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace servodrift::server {

AuthFailureLimiter::AuthFailureLimiter(AuthLimiterOptions options) : options_(options) {
  const double window_ms = static_cast<double>(std::max<std::int64_t>(1, options_.window.count()));
  per_ms_ = static_cast<double>(std::max(0, options_.max_failures)) / window_ms;
  options_.max_addresses = std::max<std::size_t>(1, options_.max_addresses);
}

void AuthFailureLimiter::Refill(Bucket& b, Clock::time_point now) const {
  if (now <= b.updated) return;
  const double ms = std::chrono::duration<double, std::milli>(now - b.updated).count();
  b.tokens = std::min(static_cast<double>(options_.max_failures), b.tokens + ms * per_ms_);
  b.updated = now;
}

std::optional<std::chrono::milliseconds> AuthFailureLimiter::Blocked(std::string_view address,
                                                                     Clock::time_point now) {
  if (options_.max_failures <= 0) return std::nullopt;
  std::lock_guard lock(mu_);
  auto it = buckets_.find(std::string(address));
  if (it == buckets_.end()) return std::nullopt;
  Bucket& b = it->second;
  Refill(b, now);
  if (b.tokens >= 1.0) return std::nullopt;
  const double wait_ms = std::ceil((1.0 - b.tokens) / per_ms_);
  return std::chrono::milliseconds(std::max<std::int64_t>(1, static_cast<std::int64_t>(wait_ms)));
}

void AuthFailureLimiter::Failure(std::string_view address, Clock::time_point now) {
  if (options_.max_failures <= 0) return;
  std::lock_guard lock(mu_);
  std::string key(address);
  auto it = buckets_.find(key);
  if (it == buckets_.end()) {
    if (buckets_.size() >= options_.max_addresses) {
      buckets_.erase(lru_.back());
      lru_.pop_back();
    }
    lru_.push_front(key);
    Bucket fresh;
    fresh.tokens = static_cast<double>(options_.max_failures);
    fresh.updated = now;
    fresh.lru = lru_.begin();
    it = buckets_.emplace(std::move(key), fresh).first;
  } else {
    lru_.splice(lru_.begin(), lru_, it->second.lru);
  }
  Bucket& b = it->second;
  Refill(b, now);
  b.tokens = std::max(0.0, b.tokens - 1.0);
}

std::size_t AuthFailureLimiter::tracked() const {
  std::lock_guard lock(mu_);
  return buckets_.size();
}

long RetryAfterSeconds(std::chrono::milliseconds wait) {
  return std::max<long>(1, static_cast<long>((wait.count() + 999) / 1000));
}

}  // namespace servodrift::server
