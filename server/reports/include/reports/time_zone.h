// The time zone printed times are written in: the lab's IANA zone (config
// `timezone`; a report's recorded meta.timezone) on Howard Hinnant's
// date/tz.h over the operating system's time zone database
// (/usr/share/zoneinfo, Debian's tzdata; libdate-tz built with USE_OS_TZDB).
// The one place where a Unix time becomes a wall-clock time: every time of a
// report's HTML and the nightly report's time of day go through it. Stored
// values and JSON stay Unix seconds (UTC).
//
// "UTC" (the default) needs no database and prints as before,
// "2026-01-03 13:02:00 UTC"; any other zone prints the wall-clock time with
// the abbreviation and the UTC offset in force at that instant,
// "2026-01-03 14:02:00 CET (+01:00)", "2026-07-03 14:02:00 CEST (+02:00)" (a
// numeric abbreviation such as "-03" is not repeated: "… (-03:00)"). Times
// past the database's last transition (2037 in Debian's files) keep the last
// rule's offset.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "core/result.h"

namespace date {
class time_zone;
}

namespace servodrift::server {

class LabTimeZone {
 public:
  // UTC.
  LabTimeZone() = default;

  // The zone called `name`: "UTC", or an IANA name the OS database holds
  // ("Europe/Berlin", links such as "US/Eastern" too). Error
  // "invalid_argument" with a message quoting the name: empty, longer than
  // 64 bytes, characters other than letters, digits and "/_+-", a leading
  // '/' or "..", or not in the database. Thread-safe (the database is loaded
  // once, on the first call that needs it).
  static core::Result<LabTimeZone> Find(std::string_view name);

  // The name it was found by ("UTC" for the default).
  const std::string& name() const { return name_; }
  // True for "UTC" (the default): times print exactly as "… UTC".
  bool utc() const { return zone_ == nullptr; }

  // The offset from UTC (seconds, east positive) and the abbreviation
  // ("CET", "CEST", "-03", "UTC") in force at `unix_s`.
  struct Offset {
    std::int64_t seconds = 0;
    std::string abbrev = "UTC";
  };
  Offset OffsetAt(double unix_s) const;

  // `unix_s` (floored to the second) as "YYYY-MM-DD hh:mm:ss UTC" for UTC,
  // else "YYYY-MM-DD hh:mm:ss ABBR (±hh:mm)" in the zone (see above); "—"
  // when not finite or |unix_s| ≥ 1e13.
  std::string Format(double unix_s) const;

  // The first instant (Unix s) strictly after `now_s` at which the zone's
  // wall clock shows hour:minute:00 — a day of 23 or 25 hours across a
  // daylight-saving change included: a time the change skips (02:30 on a
  // spring-forward night) is taken at the offset before the change (03:30
  // after it); a time that happens twice (02:30 on a fall-back night) only
  // at its first occurrence, so there is one such instant per local day.
  // Precondition: hour 0..23, minute 0..59.
  std::int64_t NextWallClock(std::int64_t now_s, int hour, int minute) const;

 private:
  const date::time_zone* zone_ = nullptr;  // nullptr: UTC; owned by the database
  std::string name_ = "UTC";
};

// Why `name` is not a zone LabTimeZone::Find accepts (the message of its
// error), nullopt when it is one. For settings and request checks.
std::optional<std::string> TimeZoneNameProblem(std::string_view name);

}  // namespace servodrift::server
