// Small JSON and text helpers shared by the API, the reports, the schedule,
// the fit report and the feed client (nlohmann::json).
#pragma once

#include <cmath>
#include <ctime>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

namespace servodrift::server {

// Unix seconds as ISO 8601 UTC, whole seconds: "2026-01-02T00:00:00Z"; "?"
// when not finite or out of range.
inline std::string UtcIso8601(double unix_s) {
  if (!std::isfinite(unix_s)) return "?";
  const std::time_t t = static_cast<std::time_t>(std::floor(unix_s));
  std::tm tm{};
  if (gmtime_r(&t, &tm) == nullptr) return "?";
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// A number, or null when it is not finite (JSON has no NaN or infinity).
inline nlohmann::json Num(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}
inline nlohmann::json Num(const std::optional<double>& v) {
  return v ? Num(*v) : nlohmann::json(nullptr);
}

// The value at a path of object keys, or null when any step is missing.
inline nlohmann::json At(const nlohmann::json& j, std::initializer_list<const char*> path) {
  const nlohmann::json* p = &j;
  for (const char* k : path) {
    if (!p->is_object()) return nullptr;
    auto it = p->find(k);
    if (it == p->end()) return nullptr;
    p = &*it;
  }
  return *p;
}

// `text` parsed, or `fallback` when it is not valid JSON.
inline nlohmann::json ParseOr(const std::string& text, nlohmann::json fallback) {
  nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  return j.is_discarded() ? fallback : j;
}

}  // namespace servodrift::server
