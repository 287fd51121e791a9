// A record file as `servodrift fit` reads it (ParseRecordCsv, wire/csv.h):
// input mistakes named by an error with its line or by a warning.
#include <gtest/gtest.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/simulator.h"
#include "wire/csv.h"

namespace servodrift::server {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Tolerances, named for what they bound.
constexpr double kRadToDegTol = 1e-7;     // an angle written in rad (9 decimals), read back in °
constexpr double kNoiseTolArcsec = 0.01;  // the heuristic's white-noise estimate, ″

core::Error RecordErrorOf(std::string_view text, const RecordReadOptions& o = {}) {
  auto r = ParseRecordCsv(text, o);
  EXPECT_FALSE(r.ok()) << "expected an error for:\n" << text;
  return r.ok() ? core::Error{} : r.error();
}

RecordRead RecordOf(std::string_view text, const RecordReadOptions& o = {}) {
  auto r = ParseRecordCsv(text, o);
  EXPECT_TRUE(r.ok()) << r.error().name() << ": " << r.error().message;
  return r.ok() ? std::move(r).value() : RecordRead{};
}

// A simulated servo record (1 Hz): the default gyro's 2° cone with the
// paper's encoder noise unless `noise` is false.
core::Series Simulated(double days, bool noise = true) {
  core::SamplingOptions s;
  s.days = days;
  s.seed = 11;
  if (noise) {
    s.noise_x_arcsec = 2.01;
    s.noise_y_arcsec = 7.45;
  }
  core::ServoOptions servo;
  servo.theta_y0_deg = 2;
  servo.drift.a0_deg_per_h = 0.01;
  servo.drift.b0_deg_per_h = -0.005;
  auto r = core::SimulateServo(s, servo);
  EXPECT_TRUE(r.ok());
  return r.ok() ? std::move(r).value() : core::Series{};
}

core::Series Scaled(core::Series s, double factor) {
  for (double& x : s.theta_x_deg) x *= factor;
  for (double& y : s.theta_y_deg) y *= factor;
  return s;
}

void ExpectSameSeries(const core::Series& a, const core::Series& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a.t_s[i], b.t_s[i]) << i;
    ASSERT_EQ(a.theta_x_deg[i], b.theta_x_deg[i]) << i;
    ASSERT_EQ(a.theta_y_deg[i], b.theta_y_deg[i]) << i;
  }
}

// ---------------------------------------------------------------- ISO ---

TEST(IsoTime, UtcZoneOffsetsAndFractions) {
  EXPECT_EQ(ParseIsoTime("2026-01-01T00:00:00Z"), 1767225600.0);
  EXPECT_EQ(ParseIsoTime("2026-01-01T00:00:00"), 1767225600.0);  // no zone: UTC
  EXPECT_EQ(ParseIsoTime("2026-01-01 00:00:00z"), 1767225600.0);
  EXPECT_EQ(ParseIsoTime("2026-03-01T12:00:00.125Z"), 1772366400.125);
  EXPECT_EQ(ParseIsoTime("2026-03-01T14:00:00.125+02:00"), 1772366400.125);
  EXPECT_EQ(ParseIsoTime("2026-03-01T14:00:00.125+0200"), 1772366400.125);
  EXPECT_EQ(ParseIsoTime("2026-03-01T07:30:00-04:30"), 1772366400.0);
  EXPECT_EQ(ParseIsoTime("2024-02-29T00:00:00Z"), 1709164800.0);  // leap day
  EXPECT_EQ(ParseIsoTime("1970-01-01T00:00:00Z"), 0.0);
  // The same double as the decimal text of Unix seconds.
  double want = 0;
  const std::string text = "1767225600.100000";
  std::from_chars(text.data(), text.data() + text.size(), want);
  EXPECT_EQ(ParseIsoTime("2026-01-01T00:00:00.100000Z"), want);
}

TEST(IsoTime, RejectsWhatIsNotADateTime) {
  for (const char* bad : {"2026-13-01T00:00:00Z", "2025-02-29T00:00:00Z", "2026-01-01T24:00:00Z",
                          "2026-01-01T00:60:00Z", "2026-01-01T00:00:00.Z", "2026-01-01T00:00:00Zx",
                          "2026-01-01T00:00:00+2", "2026-01-01", "2026-01-01X00:00:00",
                          "1767225600.0", "2026-01-01T00:00:00.1234567890Z"}) {
    EXPECT_EQ(ParseIsoTime(bad), std::nullopt) << bad;
  }
}

TEST(RecordCsv, IsoRecordEqualsUnixSecondsRecord) {
  const RecordRead unix_s = RecordOf(
      "t,theta_x,theta_y\n1767225600.000000,0.5,-0.5\n1767225600.125000,0.6,-0.4\n"
      "1767232800.5,0.7,-0.3\n");
  const RecordRead iso = RecordOf(
      "t,theta_x,theta_y\n2026-01-01T00:00:00Z,0.5,-0.5\n"
      "\"2026-01-01T01:00:00.125+01:00\",0.6,-0.4\n2026-01-01T02:00:00.5,0.7,-0.3\n");
  ExpectSameSeries(iso.series, unix_s.series);
}

TEST(RecordCsv, BadIsoTimeNamesItsLine) {
  const core::Error e =
      RecordErrorOf("t,theta_x,theta_y\n2026-01-01T00:00:00Z,0.5,-0.5\n2026-01-01T25:00:00Z,1,2\n");
  EXPECT_EQ(e.name(), "bad_row");
  EXPECT_NE(e.message.find("line 3: bad ISO-8601 time in column t"), std::string::npos)
      << e.message;
  // The wire protocols' strict parser keeps reading t as a number only.
  EXPECT_FALSE(ParseSamplesCsv("t,theta_x,theta_y\n2026-01-01T00:00:00Z,0.5,-0.5\n").ok());
}

// ----------------------------------------------------- timestamp unit ---

TEST(RecordCsv, MillisecondsAndMicrosecondsAreNamed) {
  const core::Error ms =
      RecordErrorOf("t,theta_x,theta_y\n1767225600000,0.5,-0.5\n1767225601000,0.5,-0.5\n");
  EXPECT_EQ(ms.name(), "timestamp_unit");
  EXPECT_NE(ms.message.find("milliseconds"), std::string::npos) << ms.message;
  EXPECT_NE(ms.message.find("divide by 1000"), std::string::npos) << ms.message;
  EXPECT_EQ(ms.message.rfind("line 3:", 0), 0u) << ms.message;  // the largest t

  const core::Error us =
      RecordErrorOf("t,theta_x,theta_y\n1767225600000000,0.5,-0.5\n1767225600100000,0.5,-0.5\n");
  EXPECT_EQ(us.name(), "timestamp_unit");
  EXPECT_NE(us.message.find("microseconds"), std::string::npos) << us.message;

  const core::Error ns = RecordErrorOf("t,theta_x,theta_y\n1767225600000000000,0.5,-0.5\n");
  EXPECT_NE(ns.message.find("nanoseconds"), std::string::npos) << ns.message;

  // Unix seconds (and far-future seconds below 1e11) are accepted.
  EXPECT_TRUE(ParseRecordCsv("t,theta_x,theta_y\n99999999999,0.5,-0.5\n", {}).ok());
}

// ------------------------------------------------- order and duplicates ---

TEST(RecordCsv, ShuffledAndDuplicatedRowsEqualTheCleanRecord) {
  const core::Series clean = Simulated(0.05);
  const std::string text = FormatSamplesCsv(clean);
  std::vector<std::string> rows;
  std::istringstream in(text);
  std::string header, line;
  std::getline(in, header);
  while (std::getline(in, line)) rows.push_back(line);
  const std::size_t n = rows.size();
  for (std::size_t i = 0; i < n; i += 7) rows.push_back(rows[i]);  // duplicates
  std::mt19937 rng(5);
  std::shuffle(rows.begin(), rows.end(), rng);
  std::string messy = header + "\n";
  for (const std::string& r : rows) messy += r + "\n";

  const RecordRead read = RecordOf(messy);
  const RecordRead straight = RecordOf(text);
  ExpectSameSeries(read.series, straight.series);
  EXPECT_EQ(read.rows, n + (n + 6) / 7);
  EXPECT_EQ(read.duplicates, (n + 6) / 7);
  EXPECT_GT(read.out_of_order, n / 4);
  EXPECT_EQ(straight.duplicates, 0u);
  EXPECT_EQ(straight.out_of_order, 0u);
}

TEST(RecordCsv, DuplicateKeyIsTheMicrosecond) {
  // 0.3 µs apart, both rounding to t = 10 s: the same sample key, identical
  // angles → one sample.
  const RecordRead r = RecordOf("t,theta_x,theta_y\n10.0000001,0.5,-0.5\n10.0000004,0.5,-0.5\n");
  EXPECT_EQ(r.series.size(), 1u);
  EXPECT_EQ(r.duplicates, 1u);
  // 1 µs apart: two samples.
  EXPECT_EQ(RecordOf("t,theta_x,theta_y\n10.000001,0.5,-0.5\n10.000002,0.5,-0.5\n").series.size(),
            2u);
}

TEST(RecordCsv, ConflictingDuplicateNamesBothLines) {
  const core::Error e =
      RecordErrorOf("t,theta_x,theta_y\n10,0.5,-0.5\n12,0.7,-0.3\n\n11,0.6,-0.4\n12,0.7,-0.31\n");
  EXPECT_EQ(e.name(), "conflicting_duplicate");
  EXPECT_EQ(e.message.rfind("line 6:", 0), 0u) << e.message;
  EXPECT_NE(e.message.find("line 3"), std::string::npos) << e.message;
  EXPECT_NE(e.message.find("-0.31"), std::string::npos) << e.message;
}

// ------------------------------------------------ delimiters, columns ---

TEST(RecordCsv, SemicolonAndTabDelimitersFromTheHeader) {
  const RecordRead comma = RecordOf("t,theta_x,theta_y\n10,0.5,-0.5\n11,0.6,-0.4\n");
  const RecordRead semi = RecordOf("t;theta_x;theta_y\r\n10;0.5;-0.5\r\n11; 0.6 ;-0.4\r\n");
  const RecordRead tab = RecordOf("theta_y\tt\ttheta_x\n-0.5\t10\t0.5\n-0.4\t11\t0.6\n");
  EXPECT_EQ(semi.delimiter, ';');
  EXPECT_EQ(tab.delimiter, '\t');
  ExpectSameSeries(semi.series, comma.series);
  ExpectSameSeries(tab.series, comma.series);
  // A row with commas in a ';' file is a bad row naming its line.
  const core::Error e = RecordErrorOf("t;theta_x;theta_y\n10;0,5;-0,5\n");
  EXPECT_EQ(e.name(), "bad_row");
  EXPECT_EQ(e.message.rfind("line 2:", 0), 0u) << e.message;
}

TEST(RecordCsv, ColumnMapping) {
  auto names = ParseColumnMap("t=time, theta_x=inner,theta_y=outer");
  ASSERT_TRUE(names.ok()) << names.error().message;
  EXPECT_EQ(names->t, "time");
  EXPECT_EQ(names->theta_x, "inner");
  EXPECT_EQ(names->theta_y, "outer");
  auto partial = ParseColumnMap("theta_y=outer");
  ASSERT_TRUE(partial.ok());
  EXPECT_EQ(partial->t, "t");
  EXPECT_EQ(partial->theta_y, "outer");
  EXPECT_EQ(ParseColumnMap("x=inner").error().name(), "usage");
  EXPECT_EQ(ParseColumnMap("t").error().name(), "usage");
  EXPECT_EQ(ParseColumnMap("t=").error().name(), "usage");

  RecordReadOptions o;
  o.columns = *names;
  const RecordRead r = RecordOf("time;inner;outer;temp\n10;0.5;-0.5;21\n11;0.6;-0.4;21\n", o);
  ExpectSameSeries(r.series, RecordOf("t,theta_x,theta_y\n10,0.5,-0.5\n11,0.6,-0.4\n").series);
  // The default names are then missing: the header error names the mapped ones.
  const core::Error e = RecordErrorOf("t,theta_x,theta_y\n10,0.5,-0.5\n", o);
  EXPECT_EQ(e.name(), "bad_header");
  EXPECT_NE(e.message.find("missing column time, inner, outer"), std::string::npos) << e.message;
  // Without a mapping, a header of other names suggests --columns.
  const core::Error hint = RecordErrorOf("time,inner,outer\n10,0.5,-0.5\n");
  EXPECT_NE(hint.message.find("--columns"), std::string::npos) << hint.message;
}

// ---------------------------------------------------------- angle unit ---

TEST(RecordCsv, AngleUnitsScaleToDegrees) {
  RecordReadOptions rad;
  rad.angle_unit = AngleUnit::kRad;
  const RecordRead r = RecordOf("t,theta_x,theta_y\n10,0.01,-0.02\n", rad);
  EXPECT_DOUBLE_EQ(r.series.theta_x_deg[0], 0.01 * 180 / kPi);
  EXPECT_DOUBLE_EQ(r.series.theta_y_deg[0], -0.02 * 180 / kPi);
  RecordReadOptions arcsec;
  arcsec.angle_unit = AngleUnit::kArcsec;
  const RecordRead a = RecordOf("t,theta_x,theta_y\n10,3600,-7200\n", arcsec);
  EXPECT_DOUBLE_EQ(a.series.theta_x_deg[0], 1.0);
  EXPECT_DOUBLE_EQ(a.series.theta_y_deg[0], -2.0);
  EXPECT_EQ(ParseAngleUnit("rad").value(), AngleUnit::kRad);
  EXPECT_EQ(ParseAngleUnit("grad").error().name(), "usage");
}

TEST(RecordCsv, RadianRecordReadAsDegreesIsWarned) {
  const core::Series deg = Simulated(0.2);
  const core::Series rad = Scaled(deg, kPi / 180);

  const RecordRead as_deg = RecordOf(FormatSamplesCsv(deg));
  EXPECT_TRUE(as_deg.warnings.empty());

  const RecordRead wrong = RecordOf(FormatSamplesCsv(rad));
  ASSERT_EQ(wrong.warnings.size(), 1u);
  EXPECT_EQ(wrong.warnings[0].code, "angle_unit");
  EXPECT_NE(wrong.warnings[0].message.find("--angle-unit rad"), std::string::npos);

  // Declared radians: converted, no warning.
  RecordReadOptions o;
  o.angle_unit = AngleUnit::kRad;
  const RecordRead right = RecordOf(FormatSamplesCsv(rad), o);
  EXPECT_TRUE(right.warnings.empty());
  EXPECT_NEAR(right.series.theta_y_deg[0], deg.theta_y_deg[0], kRadToDegTol);
}

TEST(RadianHeuristic, EachSignIsNeeded) {
  const core::Series deg = Simulated(0.2);
  const auto signs = LooksLikeRadians(Scaled(deg, kPi / 180));
  ASSERT_TRUE(signs.has_value());
  // The paper's 2.01″ inner noise as radians read as degrees: ~0.035″.
  EXPECT_NEAR(signs->noise_x_arcsec, 2.01 * kPi / 180, kNoiseTolArcsec);
  EXPECT_LT(signs->range_y, 0.35);
  // Degrees: the noise is arcseconds.
  EXPECT_FALSE(LooksLikeRadians(deg).has_value());
  // A noise-free degree record: quiet, but its 2° cone spans more than 0.35.
  EXPECT_FALSE(LooksLikeRadians(Simulated(0.2, false)).has_value());
  // A large angle (> π) rules radians out whatever the noise.
  core::Series big = Scaled(deg, kPi / 180);
  big.theta_x_deg[3] = 3.5;
  EXPECT_FALSE(LooksLikeRadians(big).has_value());
  // Too few samples to judge.
  core::Series few = Scaled(deg, kPi / 180);
  few.t_s.resize(50);
  few.theta_x_deg.resize(50);
  few.theta_y_deg.resize(50);
  EXPECT_FALSE(LooksLikeRadians(few).has_value());
}

}  // namespace
}  // namespace servodrift::server
