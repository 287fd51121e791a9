// The lab's time zone of printed times (see reports/time_zone.h).
#include "reports/time_zone.h"

#include <date/tz.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <utility>

namespace servodrift::server {
namespace {

constexpr std::size_t kMaxNameBytes = 64;
constexpr std::int64_t kSecondsPerDay = 86400;

// Seconds since 1970-01-01 00:00 of some clock (UTC, or a local wall clock)
// as "YYYY-MM-DD hh:mm:ss" (proleptic Gregorian, H. Hinnant's
// civil_from_days); any int64 in range gives a date, no table needed.
std::string Civil(std::int64_t secs) {
  std::int64_t days = secs / kSecondsPerDay, rem = secs % kSecondsPerDay;
  if (rem < 0) rem += kSecondsPerDay, days -= 1;
  const std::int64_t z = days + 719468;
  const std::int64_t era = (z >= 0 ? z : z - 146096) / 146097;
  const std::int64_t doe = z - era * 146097;
  const std::int64_t yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const std::int64_t doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const std::int64_t mp = (5 * doy + 2) / 153;
  const std::int64_t d = doy - (153 * mp + 2) / 5 + 1;
  const std::int64_t m = mp < 10 ? mp + 3 : mp - 9;
  const std::int64_t y = yoe + era * 400 + (m <= 2 ? 1 : 0);
  char buf[160];  // room for any long long in every field (keeps -Wformat-truncation quiet)
  std::snprintf(buf, sizeof buf, "%04lld-%02lld-%02lld %02lld:%02lld:%02lld",
                static_cast<long long>(y), static_cast<long long>(m), static_cast<long long>(d),
                static_cast<long long>(rem / 3600), static_cast<long long>(rem / 60 % 60),
                static_cast<long long>(rem % 60));
  return buf;
}

// "+01:00", "-03:30".
std::string OffsetText(std::int64_t seconds) {
  const char sign = seconds < 0 ? '-' : '+';
  const std::int64_t a = std::llabs(seconds);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%c%02lld:%02lld", sign, static_cast<long long>(a / 3600),
                static_cast<long long>(a / 60 % 60));
  return buf;
}

std::optional<std::string> SyntaxProblem(std::string_view name) {
  const auto quoted = [&] {
    std::string q = "'";
    q.append(name.substr(0, kMaxNameBytes));
    q += name.size() > kMaxNameBytes ? "…'" : "'";
    return q;
  };
  if (name.empty()) return std::string("expected an IANA zone name such as UTC or Europe/Berlin");
  if (name.size() > kMaxNameBytes) {
    return quoted() + " is not an IANA zone name (longer than " + std::to_string(kMaxNameBytes) +
           " bytes)";
  }
  for (const char ch : name) {
    const bool ok = (ch >= 'A' && ch <= 'Z') || (ch >= 'a' && ch <= 'z') ||
                    (ch >= '0' && ch <= '9') || ch == '/' || ch == '_' || ch == '+' || ch == '-';
    if (!ok) return quoted() + " is not an IANA zone name";
  }
  if (name.front() == '/' || name.find("..") != std::string_view::npos) {
    return quoted() + " is not an IANA zone name";
  }
  return std::nullopt;
}

}  // namespace

core::Result<LabTimeZone> LabTimeZone::Find(std::string_view name) {
  if (auto why = SyntaxProblem(name)) return core::Error{core::ErrorCode::kInvalidArgument, *why};
  LabTimeZone tz;
  if (name == "UTC") return tz;
  try {
    tz.zone_ = date::locate_zone(name);
    // Loads the zone's rules now, so that a file the database lists but
    // cannot read is an error here, not at the first time printed.
    (void)tz.zone_->get_info(date::sys_seconds{});
  } catch (const std::exception&) {
    return core::Error{core::ErrorCode::kInvalidArgument,
                       "unknown zone '" + std::string(name) +
                           "' (not in the time zone database /usr/share/zoneinfo; e.g. UTC, "
                           "Europe/Berlin, America/New_York)"};
  }
  tz.name_ = std::string(name);
  return tz;
}

std::optional<std::string> TimeZoneNameProblem(std::string_view name) {
  auto tz = LabTimeZone::Find(name);
  if (tz) return std::nullopt;
  return tz.error().message;
}

LabTimeZone::Offset LabTimeZone::OffsetAt(double unix_s) const {
  if (zone_ == nullptr || !std::isfinite(unix_s)) return {};
  const date::sys_seconds t{std::chrono::seconds(static_cast<std::int64_t>(std::floor(unix_s)))};
  const date::sys_info info = zone_->get_info(t);
  return {static_cast<std::int64_t>(info.offset.count()), info.abbrev};
}

std::string LabTimeZone::Format(double unix_s) const {
  if (!(std::abs(unix_s) < 1e13)) return "—";
  const auto secs = static_cast<std::int64_t>(std::floor(unix_s));
  if (zone_ == nullptr) return Civil(secs) + " UTC";
  const Offset o = OffsetAt(unix_s);
  const std::string offset = OffsetText(o.seconds);
  // A numeric abbreviation ("-03") says no more than the offset.
  const bool numeric = o.abbrev.empty() || o.abbrev.front() == '+' || o.abbrev.front() == '-';
  std::string out = Civil(secs + o.seconds);
  if (!numeric) out += ' ' + o.abbrev;
  out += " (";
  out += offset;
  out += ')';
  return out;
}

std::int64_t LabTimeZone::NextWallClock(std::int64_t now_s, int hour, int minute) const {
  using std::chrono::seconds;
  const std::int64_t wall = static_cast<std::int64_t>(hour) * 3600 + minute * 60;
  // The local day `now` falls on, then the next ones: a DST change moves a
  // wall time by at most a few hours, so the answer is within three days.
  const std::int64_t offset_now = OffsetAt(static_cast<double>(now_s)).seconds;
  std::int64_t day = (now_s + offset_now) / kSecondsPerDay;
  if ((now_s + offset_now) % kSecondsPerDay < 0) day -= 1;
  for (int k = -1; k < 3; ++k) {
    const std::int64_t local = (day + k) * kSecondsPerDay + wall;
    std::int64_t t = local;  // UTC: the wall clock is the instant
    if (zone_ != nullptr) {
      const date::local_seconds lt{seconds(local)};
      const date::local_info li = zone_->get_info(lt);
      // unique and ambiguous: the (first) occurrence; nonexistent: at the
      // offset before the change, which lands after the skipped hour.
      t = local - static_cast<std::int64_t>(li.first.offset.count());
    }
    if (t > now_s) return t;
  }
  return now_s + kSecondsPerDay;  // unreachable for hour/minute in range
}

}  // namespace servodrift::server
