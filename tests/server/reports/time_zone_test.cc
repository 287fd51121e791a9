// The lab's time zone of printed times: names found or refused, winter and
// summer offsets, abbreviations, and the wall-clock times of a DST day.
#include "reports/time_zone.h"

#include <gtest/gtest.h>
#include <stdlib.h>

#include <cmath>
#include <ctime>
#include <limits>
#include <optional>
#include <string>

#include "support/scoped_tz.h"

namespace servodrift::server {
namespace {

// Unix seconds of a UTC calendar time.
std::int64_t Utc(int y, int mo, int d, int h, int mi, int s = 0) {
  std::tm t{};
  t.tm_year = y - 1900;
  t.tm_mon = mo - 1;
  t.tm_mday = d;
  t.tm_hour = h;
  t.tm_min = mi;
  t.tm_sec = s;
  return static_cast<std::int64_t>(::timegm(&t));
}

using test_support::ScopedTz;

LabTimeZone Zone(const char* name) {
  auto z = LabTimeZone::Find(name);
  EXPECT_TRUE(z.ok()) << name << ": " << z.error().message;
  return z.ok() ? *z : LabTimeZone();
}

TEST(LabTimeZoneTest, UtcIsTheDefaultAndPrintsAsBefore) {
  const LabTimeZone utc;
  EXPECT_TRUE(utc.utc());
  EXPECT_EQ(utc.name(), "UTC");
  const double t = static_cast<double>(Utc(2026, 1, 3, 13, 2, 7)) + 0.9;  // floored
  EXPECT_EQ(utc.Format(t), "2026-01-03 13:02:07 UTC");
  EXPECT_EQ(Zone("UTC").Format(t), "2026-01-03 13:02:07 UTC");
  EXPECT_TRUE(Zone("UTC").utc());
  EXPECT_EQ(utc.OffsetAt(t).seconds, 0);
  EXPECT_EQ(utc.Format(-1), "1969-12-31 23:59:59 UTC");
  EXPECT_EQ(utc.Format(std::nan("")), "—");
  EXPECT_EQ(utc.Format(std::numeric_limits<double>::infinity()), "—");
  EXPECT_EQ(utc.Format(1e13), "—");
}

TEST(LabTimeZoneTest, WinterAndSummerTimesCarryTheirAbbreviationAndOffset) {
  ScopedTz tz("America/Los_Angeles");  // not consulted
  const LabTimeZone berlin = Zone("Europe/Berlin");
  EXPECT_FALSE(berlin.utc());
  EXPECT_EQ(berlin.name(), "Europe/Berlin");
  const auto winter = static_cast<double>(Utc(2026, 1, 3, 13, 2));
  const auto summer = static_cast<double>(Utc(2026, 7, 3, 12, 2));
  EXPECT_EQ(berlin.Format(winter), "2026-01-03 14:02:00 CET (+01:00)");
  EXPECT_EQ(berlin.Format(summer), "2026-07-03 14:02:00 CEST (+02:00)");
  EXPECT_EQ(berlin.OffsetAt(winter).seconds, 3600);
  EXPECT_EQ(berlin.OffsetAt(summer).seconds, 7200);
  EXPECT_EQ(berlin.OffsetAt(summer).abbrev, "CEST");
  // The change itself (2026-03-29 01:00 UTC): the last second of CET, the
  // first of CEST.
  EXPECT_EQ(berlin.Format(static_cast<double>(Utc(2026, 3, 29, 0, 59, 59))),
            "2026-03-29 01:59:59 CET (+01:00)");
  EXPECT_EQ(berlin.Format(static_cast<double>(Utc(2026, 3, 29, 1, 0))),
            "2026-03-29 03:00:00 CEST (+02:00)");
  // West of Greenwich, a date line crossed, half hours, numeric abbreviations.
  EXPECT_EQ(Zone("America/New_York").Format(winter), "2026-01-03 08:02:00 EST (-05:00)");
  EXPECT_EQ(Zone("Asia/Kolkata").Format(winter), "2026-01-03 18:32:00 IST (+05:30)");
  EXPECT_EQ(Zone("Pacific/Auckland").Format(winter), "2026-01-04 02:02:00 NZDT (+13:00)");
  EXPECT_EQ(Zone("America/Sao_Paulo").Format(winter), "2026-01-03 10:02:00 (-03:00)");
}

TEST(LabTimeZoneTest, BadNamesAreRefusedWithTheNameInTheMessage) {
  for (const char* bad : {"Mars/Olympus", "Europe/Berlín", "Europe/Paris ", "../../etc/passwd",
                          "/etc/localtime", "Europe/../Europe/Paris", "", "Europe/Berlin\n"}) {
    auto z = LabTimeZone::Find(bad);
    ASSERT_FALSE(z.ok()) << bad;
    EXPECT_EQ(z.error().name(), "invalid_argument") << bad;
    const std::string& m = z.error().message;
    if (*bad != '\0') {
      EXPECT_NE(m.find(std::string("'") + bad), std::string::npos) << m;
    } else {
      EXPECT_NE(m.find("expected an IANA zone name"), std::string::npos) << m;
    }
    EXPECT_EQ(TimeZoneNameProblem(bad), m);
  }
  EXPECT_NE(LabTimeZone::Find("Mars/Olympus").error().message.find("unknown zone 'Mars/Olympus'"),
            std::string::npos);
  // Bounded: a long name is refused without a lookup, and quoted cut.
  const std::string longname(5000, 'A');
  auto z = LabTimeZone::Find(longname);
  ASSERT_FALSE(z.ok());
  EXPECT_LT(z.error().message.size(), 200u);
  EXPECT_EQ(TimeZoneNameProblem("Europe/Berlin"), std::nullopt);
  EXPECT_EQ(TimeZoneNameProblem("UTC"), std::nullopt);
}

TEST(LabTimeZoneTest, NextWallClockInUtcAndOnDstDays) {
  const LabTimeZone utc;
  EXPECT_EQ(utc.NextWallClock(Utc(2026, 1, 3, 1, 0), 2, 0), Utc(2026, 1, 3, 2, 0));
  EXPECT_EQ(utc.NextWallClock(Utc(2026, 1, 3, 2, 0), 2, 0), Utc(2026, 1, 4, 2, 0));
  const LabTimeZone ny = Zone("America/New_York");
  // 2026-03-08 02:00 EST → 03:00 EDT: 02:30 is skipped and taken at EST
  // (07:30 UTC = 03:30 EDT); 2026-11-01 02:00 EDT → 01:00 EST: 01:30 twice,
  // taken once, at EDT.
  EXPECT_EQ(ny.NextWallClock(Utc(2026, 3, 7, 12, 0), 2, 30), Utc(2026, 3, 8, 7, 30));
  EXPECT_EQ(ny.NextWallClock(Utc(2026, 3, 8, 7, 30), 2, 30), Utc(2026, 3, 9, 6, 30));
  EXPECT_EQ(ny.NextWallClock(Utc(2026, 10, 31, 12, 0), 1, 30), Utc(2026, 11, 1, 5, 30));
  EXPECT_EQ(ny.NextWallClock(Utc(2026, 11, 1, 5, 30), 1, 30), Utc(2026, 11, 2, 6, 30));
  // Midnight: the local day, not the UTC one (23:00 EST is 04:00 UTC).
  EXPECT_EQ(ny.NextWallClock(Utc(2026, 1, 3, 3, 0), 0, 0), Utc(2026, 1, 3, 5, 0));
}

}  // namespace
}  // namespace servodrift::server
