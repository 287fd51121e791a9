// `servodrift fit` on records with the input mistakes users make (the real
// binary, SERVODRIFT_BINARY): radians, millisecond timestamps, ISO-8601
// times, shuffled and duplicated rows, other delimiters and column names,
// and records that do not cover the plan's windows.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "support/process.h"

namespace {

using nlohmann::json;
namespace fs = std::filesystem;

constexpr double kPi = 3.14159265358979323846;
// Tolerances, named for what they bound.
constexpr double kUnitRoundTripArcsec = 0.01;  // residual std, record in rad/″ vs in degrees
constexpr double kCoverageTol = 1e-4;          // a window's coverage (a fraction)
constexpr double kGapDurationTolS = 1.0;       // a gap's length: one 1 Hz sample interval

using Output = servodrift::test_support::ShellOutput;

std::string ReadFile(const fs::path& p) {
  return servodrift::test_support::ReadWholeFile(p.string());
}

struct Row {
  std::string t, x, y;  // the simulator's text
};

// The rows of a `t,theta_x,theta_y` file.
std::vector<Row> Rows(const std::string& text) {
  std::vector<Row> rows;
  std::istringstream in(text);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    const std::size_t a = line.find(','), b = line.find(',', a + 1);
    rows.push_back(Row{line.substr(0, a), line.substr(a + 1, b - a - 1), line.substr(b + 1)});
  }
  return rows;
}

std::string Num(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

// "1767225600.100000" as ISO-8601 with `offset_h` hours of zone offset
// (0: 'Z').
std::string Iso(const std::string& t, int offset_h) {
  const std::size_t dot = t.find('.');
  const std::time_t secs = std::stoll(t.substr(0, dot)) + offset_h * 3600;
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  std::string s = buf;
  if (dot != std::string::npos) s += t.substr(dot);
  if (offset_h == 0) return s + "Z";
  char zone[16];
  std::snprintf(zone, sizeof zone, "%+03d:00", offset_h);
  return s + zone;
}

class CliInputTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    char tmpl[] = "/tmp/servodrift_cli_input_test_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = new fs::path(tmpl);
    // The default gyro (2° cone, encoder noise 2.01″ / 7.45″), 3 days at 1 Hz.
    ASSERT_EQ(Run("simulate --seed 21 --out " + Path("clean.csv")).exit_code, 0);
    rows_ = new std::vector<Row>(Rows(ReadFile(Path("clean.csv"))));
    ASSERT_EQ(rows_->size(), 3u * 86400u);
    const Output o = Run("fit " + Path("clean.csv"));
    ASSERT_EQ(o.exit_code, 0) << o.err;
    clean_ = new json(json::parse(o.out));
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*dir_, ec);
    delete dir_;
    delete rows_;
    delete clean_;
  }

  static std::string Path(const std::string& name) { return (*dir_ / name).string(); }

  static Output Run(const std::string& args) {
    return servodrift::test_support::RunShell(std::string("'") + SERVODRIFT_BINARY + "' " + args,
                                              Path("stderr.txt"));
  }

  // Writes `header` and one line per row made by `line`.
  static void WriteRows(const std::string& name, const std::string& header,
                        const std::vector<Row>& rows,
                        const std::function<std::string(const Row&)>& line) {
    std::ofstream out(Path(name), std::ios::binary);
    out << header << "\n";
    for (const Row& r : rows) out << line(r) << "\n";
  }

  static json FitJson(const std::string& args) {
    const Output o = Run("fit " + args);
    EXPECT_EQ(o.exit_code, 0) << o.err << o.out;
    return o.exit_code == 0 ? json::parse(o.out) : json();
  }

  // The fitted numbers of a fit JSON: equal records give equal numbers.
  static void ExpectSameFit(const json& a, const json& b) {
    for (const char* key : {"windows", "model", "drift", "residuals", "verdict"}) {
      EXPECT_EQ(a[key], b[key]) << key;
    }
  }

  static bool HasWarning(const json& j, const std::string& code) {
    for (const json& w : j["warnings"]) {
      if (w["code"] == code) return true;
    }
    return false;
  }

  static fs::path* dir_;
  static std::vector<Row>* rows_;
  static json* clean_;
};
fs::path* CliInputTest::dir_ = nullptr;
std::vector<Row>* CliInputTest::rows_ = nullptr;
json* CliInputTest::clean_ = nullptr;

TEST_F(CliInputTest, CleanRecordHasNoWarnings) {
  ASSERT_TRUE(clean_->contains("warnings"));
  EXPECT_TRUE((*clean_)["warnings"].is_array());
  EXPECT_TRUE((*clean_)["warnings"].empty()) << (*clean_)["warnings"];
  EXPECT_EQ((*clean_)["input"]["rows"], 3 * 86400);
  EXPECT_EQ((*clean_)["input"]["duplicates"], 0);
  EXPECT_EQ((*clean_)["input"]["angle_unit"], "deg");
  EXPECT_EQ((*clean_)["options"]["min_coverage"], 0.9);
}

TEST_F(CliInputTest, RadiansReadAsDegreesAreWarnedAndReadWithAngleUnit) {
  WriteRows("rad.csv", "t,theta_x,theta_y", *rows_, [](const Row& r) {
    return r.t + "," + Num(std::stod(r.x) * kPi / 180, 12) + "," +
           Num(std::stod(r.y) * kPi / 180, 12);
  });
  const json wrong = FitJson(Path("rad.csv"));
  ASSERT_TRUE(HasWarning(wrong, "angle_unit")) << wrong["warnings"];
  // The tiny "residuals" that made a radian record pass.
  EXPECT_LT(wrong["residuals"]["inner"]["std_arcsec"].get<double>(), 0.1);
  const Output table = Run("fit " + Path("rad.csv") + " --format table");
  EXPECT_EQ(table.exit_code, 0);
  EXPECT_NE(table.out.find("Warnings:\n  ! angle_unit: the angles look like radians"),
            std::string::npos)
      << table.out;

  const json right = FitJson(Path("rad.csv") + " --angle-unit rad");
  EXPECT_TRUE(right["warnings"].empty()) << right["warnings"];
  EXPECT_EQ(right["input"]["angle_unit"], "rad");
  EXPECT_NEAR(right["residuals"]["inner"]["std_arcsec"].get<double>(),
              (*clean_)["residuals"]["inner"]["std_arcsec"].get<double>(), kUnitRoundTripArcsec);
  EXPECT_NEAR(right["residuals"]["outer"]["std_arcsec"].get<double>(),
              (*clean_)["residuals"]["outer"]["std_arcsec"].get<double>(), kUnitRoundTripArcsec);

  WriteRows("arcsec.csv", "t,theta_x,theta_y", *rows_, [](const Row& r) {
    return r.t + "," + Num(std::stod(r.x) * 3600, 6) + "," + Num(std::stod(r.y) * 3600, 6);
  });
  const json arcsec = FitJson(Path("arcsec.csv") + " --angle-unit arcsec");
  EXPECT_NEAR(arcsec["residuals"]["outer"]["std_arcsec"].get<double>(),
              (*clean_)["residuals"]["outer"]["std_arcsec"].get<double>(), kUnitRoundTripArcsec);
  EXPECT_EQ(Run("fit " + Path("clean.csv") + " --angle-unit grad").exit_code, 1);
}

TEST_F(CliInputTest, MillisecondAndMicrosecondTimestampsAreNamed) {
  WriteRows("ms.csv", "t,theta_x,theta_y", *rows_, [](const Row& r) {
    return Num(std::round(std::stod(r.t) * 1000), 0) + "," + r.x + "," + r.y;
  });
  const Output ms = Run("fit " + Path("ms.csv"));
  EXPECT_EQ(ms.exit_code, 2);
  const json e = json::parse(ms.out)["error"];
  EXPECT_EQ(e["code"], "timestamp_unit");
  const std::string m = e["message"];
  EXPECT_EQ(m.rfind("line ", 0), 0u) << m;
  EXPECT_NE(m.find("milliseconds"), std::string::npos) << m;
  EXPECT_NE(m.find("divide by 1000"), std::string::npos) << m;
  EXPECT_NE(ms.err.find("timestamp_unit"), std::string::npos) << ms.err;

  WriteRows("us.csv", "t,theta_x,theta_y", std::vector<Row>(rows_->begin(), rows_->begin() + 100),
            [](const Row& r) {
              return Num(std::round(std::stod(r.t) * 1e6), 0) + "," + r.x + "," + r.y;
            });
  const Output us = Run("fit " + Path("us.csv"));
  EXPECT_EQ(us.exit_code, 2);
  EXPECT_EQ(json::parse(us.out)["error"]["code"], "timestamp_unit");
  EXPECT_NE(us.out.find("microseconds"), std::string::npos) << us.out;
}

TEST_F(CliInputTest, IsoTimesFitLikeUnixSeconds) {
  std::size_t i = 0;
  WriteRows("iso.csv", "t,theta_x,theta_y", *rows_, [&i](const Row& r) {
    // Every third row with a +02:00 offset, the others in UTC ('Z').
    return Iso(r.t, i++ % 3 == 0 ? 2 : 0) + "," + r.x + "," + r.y;
  });
  const json iso = FitJson(Path("iso.csv"));
  ExpectSameFit(iso, *clean_);
  // No zone: UTC.
  WriteRows("iso_nozone.csv", "t,theta_x,theta_y", *rows_, [](const Row& r) {
    std::string t = Iso(r.t, 0);
    t.pop_back();
    return t + "," + r.x + "," + r.y;
  });
  ExpectSameFit(FitJson(Path("iso_nozone.csv")), *clean_);
}

TEST_F(CliInputTest, ShuffledAndDuplicatedRowsFitLikeTheCleanFile) {
  std::vector<Row> rows = *rows_;
  const std::size_t n = rows.size();
  for (std::size_t i = 0; i < n; i += 100) rows.push_back(rows[i]);  // 2592 duplicates
  std::mt19937 rng(9);
  std::shuffle(rows.begin(), rows.end(), rng);
  WriteRows("messy.csv", "t,theta_x,theta_y", rows,
            [](const Row& r) { return r.t + "," + r.x + "," + r.y; });
  const json messy = FitJson(Path("messy.csv"));
  ExpectSameFit(messy, *clean_);
  EXPECT_EQ(messy["input"]["duplicates"], 2592);
  EXPECT_EQ(messy["input"]["rows"], n + 2592);
  EXPECT_EQ(messy["input"]["samples"], n);
  EXPECT_GT(messy["input"]["out_of_order"].get<int>(), 1000);
}

TEST_F(CliInputTest, ConflictingDuplicateNamesBothLines) {
  std::vector<Row> rows(rows_->begin(), rows_->begin() + 1000);
  Row changed = rows[10];  // line 12 of the file (header is line 1)
  changed.x = Num(std::stod(changed.x) + 0.001, 9);
  rows.push_back(changed);  // line 1002
  WriteRows("conflict.csv", "t,theta_x,theta_y", rows,
            [](const Row& r) { return r.t + "," + r.x + "," + r.y; });
  const Output o = Run("fit " + Path("conflict.csv"));
  EXPECT_EQ(o.exit_code, 2);
  const json e = json::parse(o.out)["error"];
  EXPECT_EQ(e["code"], "conflicting_duplicate");
  const std::string m = e["message"];
  EXPECT_EQ(m.rfind("line 1002:", 0), 0u) << m;
  EXPECT_NE(m.find("line 12 "), std::string::npos) << m;
}

TEST_F(CliInputTest, SemicolonTabAndMappedColumnsFitLikeTheCleanFile) {
  WriteRows("semi.csv", "time;inner;outer;temp_c", *rows_,
            [](const Row& r) { return r.t + ";" + r.x + ";" + r.y + ";21.5"; });
  const json semi = FitJson(Path("semi.csv") + " --columns t=time,theta_x=inner,theta_y=outer");
  ExpectSameFit(semi, *clean_);
  EXPECT_EQ(semi["input"]["delimiter"], ";");

  WriteRows("tab.tsv", "theta_y\tt\ttheta_x", *rows_,
            [](const Row& r) { return r.y + "\t" + r.t + "\t" + r.x; });
  const json tab = FitJson(Path("tab.tsv"));
  ExpectSameFit(tab, *clean_);
  EXPECT_EQ(tab["input"]["delimiter"], "tab");

  // Without the mapping: a bad_header naming what is missing, and the hint.
  const Output unmapped = Run("fit " + Path("semi.csv"));
  EXPECT_EQ(unmapped.exit_code, 2);
  const json e = json::parse(unmapped.out)["error"];
  EXPECT_EQ(e["code"], "bad_header");
  EXPECT_NE(e["message"].get<std::string>().find("line 1: missing column t, theta_x, theta_y"),
            std::string::npos)
      << e;
  EXPECT_NE(e["message"].get<std::string>().find("--columns"), std::string::npos) << e;
  const Output bad_map = Run("fit " + Path("semi.csv") + " --columns x=inner");
  EXPECT_EQ(bad_map.exit_code, 1);
  EXPECT_NE(bad_map.err.find("unknown key 'x'"), std::string::npos) << bad_map.err;
}

TEST_F(CliInputTest, SixtyHourRecordIsInsufficientDataWithItsGap) {
  ASSERT_EQ(Run("simulate --seed 21 --days 2.5 --out " + Path("60h.csv")).exit_code, 0);
  const Output o = Run("fit " + Path("60h.csv"));
  ASSERT_EQ(o.exit_code, 0) << o.err << o.out;
  const json j = json::parse(o.out);
  EXPECT_EQ(j["verdict"]["result"], "insufficient_data");
  EXPECT_EQ(j["status"], "insufficient_data");
  EXPECT_EQ(j["min_coverage"], 0.9);
  EXPECT_FALSE(j.contains("model"));
  EXPECT_EQ(j["fit_window"]["coverage"], 1.0);
  EXPECT_NEAR(j["eval_window"]["coverage"].get<double>(), 0.5, kCoverageTol);
  ASSERT_EQ(j["eval_window"]["gaps"].size(), 1u);
  const json gap = j["eval_window"]["gaps"][0];
  const double start = 1767225600.0;                              // the simulator's default start
  EXPECT_EQ(gap["to"].get<double>(), start + 72 * 3600.0);        // the window's end
  EXPECT_EQ(gap["from"].get<double>(), start + 60 * 3600.0 - 1);  // the last sample
  EXPECT_NEAR(gap["duration_s"].get<double>(), 12 * 3600.0, kGapDurationTolS);
  EXPECT_TRUE(HasWarning(j, "low_coverage")) << j["warnings"];

  const Output table = Run("fit " + Path("60h.csv") + " --format table");
  EXPECT_EQ(table.exit_code, 0);
  for (const char* s : {"INSUFFICIENT_DATA", "coverage 0.500",
                        "gap from 1767441599.000 to "
                        "1767484800.000 (43201.0 s)",
                        "low_coverage"}) {
    EXPECT_NE(table.out.find(s), std::string::npos) << s << "\n" << table.out;
  }

  // A lower minimum: fitted, the low coverage still named.
  const json fitted = FitJson(Path("60h.csv") + " --min-coverage 0.4");
  EXPECT_TRUE(fitted.contains("model"));
  const std::string result = fitted["verdict"]["result"];
  EXPECT_TRUE(result == "pass" || result == "marginal" || result == "fail") << result;
  EXPECT_EQ(fitted["windows"]["eval"]["samples"], 43200);
  EXPECT_TRUE(HasWarning(fitted, "low_coverage")) << fitted["warnings"];
  EXPECT_EQ(Run("fit " + Path("60h.csv") + " --min-coverage 1.5").exit_code, 1);
}

TEST_F(CliInputTest, HelpNamesTheInputOptions) {
  const Output o = Run("fit --help");
  EXPECT_EQ(o.exit_code, 0);
  for (const char* s :
       {"--angle-unit", "deg | rad | arcsec", "--columns", "--min-coverage", "ISO-8601",
        "insufficient_data", "timestamp_unit", "low_coverage", "angle_unit"}) {
    EXPECT_NE(o.out.find(s), std::string::npos) << s << "\n" << o.out;
  }
}

}  // namespace
