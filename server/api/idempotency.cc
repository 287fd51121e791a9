// HTTP API, Idempotency-Key on the POSTs that create (tables, runs, fits,
// reports): a repeated request gets the stored first answer (api/api.h,
// Api::Impl::Idempotent).
#include <spdlog/spdlog.h>

#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <variant>

#include "api_impl.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

constexpr double kIdempotencyTtlS = 24 * 3600.0;
constexpr std::size_t kMaxKeyBytes = 255;

// A key is 1..255 printable ASCII characters (RFC 9110 field values,
// without control characters).
bool UsableKey(std::string_view key) {
  if (key.empty() || key.size() > kMaxKeyBytes) return false;
  for (const char ch : key) {
    if (ch < 0x21 || ch > 0x7e) return false;
  }
  return true;
}

}  // namespace

Handler Api::Impl::Idempotent(Handler h) {
  return [this, h = std::move(h)](Request& req, const PathParams& p, Reply reply) {
    const std::string key(req.Header("idempotency-key"));
    if (key.empty()) return h(req, p, std::move(reply));
    if (!UsableKey(key)) {
      return reply(Response::Error(core::ErrorCode::kBadParam,
                                   "Idempotency-Key: expected 1..255 printable ASCII characters "
                                   "without spaces (e.g. a UUID)"));
    }
    const std::string route = req.method + " " + req.path;
    const std::string digest = HashToken(req.body);
    const double now = NowUnixSeconds();
    auto stored = readers.With([&](StoreReader& r) {
      return r.GetIdempotentResponse(route, key, now - kIdempotencyTtlS);
    });
    if (!stored) return reply(Response::FromError(stored.error()));
    if (*stored) {
      const IdempotentResponse& first = **stored;
      if (first.body_sha256 != digest) {
        return reply(Response::Error(
            core::ErrorCode::kIdempotencyConflict,
            "Idempotency-Key '" + key + "' was used at " + UtcIso8601(first.created_at) +
                " for a request with another body; use a new key for a new request"));
      }
      Response r = Response::Text(first.status, first.response, first.content_type);
      r.headers.emplace_back("Idempotent-Replayed", "true");
      return reply(std::move(r));
    }
    const std::string slot = route + '\n' + key;
    {
      std::lock_guard lock(idempotency_mu);
      if (!idempotency_in_flight.insert(slot).second) {
        Response r = Response::Error(
            core::ErrorCode::kAlreadyExists,
            "a request with Idempotency-Key '" + key + "' is in progress; retry when it is done");
        r.headers.emplace_back("Retry-After", "1");
        return reply(std::move(r));
      }
    }
    const auto release = [this, slot] {
      std::lock_guard lock(idempotency_mu);
      idempotency_in_flight.erase(slot);
    };
    // A success is kept (after the resource's own commit, in a second write:
    // a crash between the two forgets the key, never the resource), then
    // sent; an error is sent and not kept, so the request may be repeated.
    Reply keep = [this, route, key, digest, reply, release](Response r) {
      if (r.status < 200 || r.status >= 300 || r.stream) {
        release();
        return reply(std::move(r));
      }
      auto record = std::make_shared<IdempotentResponse>();
      record->route = route;
      record->key = key;
      record->body_sha256 = digest;
      record->status = r.status;
      record->content_type = r.content_type;
      record->response = r.body;
      record->created_at = NowUnixSeconds();
      auto answer = std::make_shared<Response>(std::move(r));
      const bool queued = server::SubmitWrite<std::monostate>(
          *writer,
          [record](Store& s) {
            return s.SaveIdempotentResponse(*record, record->created_at - kIdempotencyTtlS);
          },
          [reply, answer, release, route](core::Result<std::monostate> saved) {
            if (!saved) {
              spdlog::warn("api: Idempotency-Key of {} not kept: {}", route, saved.error().message);
            }
            release();
            reply(std::move(*answer));
          });
      if (!queued) {
        spdlog::warn("api: Idempotency-Key of {} not kept: the writer queue is full", route);
        release();
        reply(std::move(*answer));
      }
    };
    try {
      h(req, p, std::move(keep));
    } catch (...) {
      release();
      throw;
    }
  };
}

}  // namespace servodrift::server
