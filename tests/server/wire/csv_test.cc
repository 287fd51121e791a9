// CSV reader/writer: the file format of `servodrift simulate` and `fit`.
#include "wire/csv.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <thread>

namespace servodrift::server {
namespace {

// Tolerances of the CSV round trip (6 decimals for t, 9 for angles), named
// for what they bound: half a unit of the last written digit, plus the
// double's own spacing (2.4e-7 s near 1.8e9 s; ~1e-15 near 3°).
constexpr double kTimeRoundTripS = 0.5e-6 + 2.5e-7;
constexpr double kAngleRoundTripDeg = 0.5e-9 + 1e-15;
// The same, looser: one unit of the last written digit.
constexpr double kTimeDigitS = 1e-6;
constexpr double kAngleDigitDeg = 1e-9;

core::Error ErrorOf(std::string_view text) {
  auto r = ParseSamplesCsv(text);
  EXPECT_FALSE(r.ok()) << "expected an error for:\n" << text;
  return r.ok() ? core::Error{} : r.error();
}

TEST(CsvHeader, ColumnsByNameInAnyOrderWithExtras) {
  auto h = ParseCsvHeader(" theta_y , temp,t,theta_x ,serial\r");
  ASSERT_TRUE(h.ok()) << h.error().message;
  EXPECT_EQ(h->theta_y, 0);
  EXPECT_EQ(h->t, 2);
  EXPECT_EQ(h->theta_x, 3);
  EXPECT_EQ(h->count, 5);
}

TEST(CsvHeader, QuotedNamesAndByteOrderMark) {
  auto h = ParseCsvHeader("\xEF\xBB\xBF\"t\",\"theta_x\",\"theta_y\"");
  ASSERT_TRUE(h.ok()) << h.error().message;
  EXPECT_EQ(h->t, 0);
  EXPECT_EQ(h->theta_y, 2);
}

TEST(CsvHeader, MissingColumnIsNamed) {
  auto h = ParseCsvHeader("t,theta_x,thetay");
  ASSERT_FALSE(h.ok());
  EXPECT_EQ(h.error().name(), "bad_header");
  EXPECT_NE(h.error().message.find("missing column theta_y"), std::string::npos)
      << h.error().message;
}

TEST(CsvHeader, AllMissingColumnsAreNamed) {
  auto h = ParseCsvHeader("1767225600.0,0.1,0.2");
  ASSERT_FALSE(h.ok());
  EXPECT_NE(h.error().message.find("t, theta_x, theta_y"), std::string::npos) << h.error().message;
}

TEST(CsvHeader, DuplicateColumnIsAnError) {
  auto h = ParseCsvHeader("t,theta_x,theta_y,t");
  ASSERT_FALSE(h.ok());
  EXPECT_EQ(h.error().name(), "bad_header");
  EXPECT_NE(h.error().message.find("duplicate column 't'"), std::string::npos);
}

TEST(CsvSample, ParsesAndRejects) {
  const CsvColumns cols{0, 1, 2, 3};
  Sample s;
  EXPECT_EQ(ParseCsvSample("1.5,+2e-3, -0.25 ", cols, s), std::nullopt);
  EXPECT_DOUBLE_EQ(s.t_s, 1.5);
  EXPECT_DOUBLE_EQ(s.theta_x_deg, 2e-3);
  EXPECT_DOUBLE_EQ(s.theta_y_deg, -0.25);

  auto reason = [&](std::string_view line) { return ParseCsvSample(line, cols, s).value_or(""); };
  EXPECT_EQ(reason("1,2x,3"), "bad number in column theta_x: '2x'");
  EXPECT_EQ(reason("1,2,abc"), "bad number in column theta_y: 'abc'");
  EXPECT_EQ(reason("1,,3"), "missing value in column theta_x");
  EXPECT_EQ(reason("1,2,3,4"), "too many fields: 4 where the header has 3");
  EXPECT_EQ(reason("1,2"), "too few fields: 2 where the header has 3 (missing column theta_y)");
  EXPECT_EQ(reason("1,nan,3"), "non-finite value in column theta_x: 'nan'");
  EXPECT_EQ(reason("inf,2,3"), "non-finite value in column t: 'inf'");
  EXPECT_EQ(reason("1,2,1e999"), "number out of range in column theta_y: '1e999'");
  EXPECT_EQ(reason("1,+-2,3"), "bad number in column theta_x: '+-2'");
  EXPECT_EQ(reason("1,+,3"), "bad number in column theta_x: '+'");
  EXPECT_EQ(reason("1,2 3,3"), "bad number in column theta_x: '2 3'");
  EXPECT_EQ(reason("0x10,2,3"), "bad number in column t: '0x10'");
}

TEST(CsvParse, MinimalDocument) {
  auto r = ParseSamplesCsv("t,theta_x,theta_y\n1,0.5,-0.5\n2,0.6,-0.4\n");
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), 2u);
  EXPECT_EQ(r->t_s[1], 2.0);
  EXPECT_EQ(r->theta_x_deg[0], 0.5);
  EXPECT_EQ(r->theta_y_deg[1], -0.4);
}

TEST(CsvParse, CrlfBlankLinesTrailingWhitespaceNoFinalNewline) {
  auto r = ParseSamplesCsv(
      "\r\n\n  t , theta_x , theta_y  \r\n1,0.5,-0.5 \t\r\n\r\n   \r\n2,0.6,-0.4\r\n\n3,0.7,-0.3");
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), 3u);
  EXPECT_EQ(r->t_s[2], 3.0);
  EXPECT_EQ(r->theta_y_deg[2], -0.3);
}

TEST(CsvParse, ReorderedAndExtraColumns) {
  auto r =
      ParseSamplesCsv("serial,theta_y,t,temp_c,theta_x\nA1,-0.5,10,21.5,0.5\nA1,-0.4,11,,0.6\n");
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), 2u);
  EXPECT_EQ(r->t_s[0], 10.0);
  EXPECT_EQ(r->theta_x_deg[0], 0.5);
  EXPECT_EQ(r->theta_y_deg[0], -0.5);
  // An empty *extra* field is fine; only t, theta_x, theta_y must be numbers.
  EXPECT_EQ(r->theta_x_deg[1], 0.6);
}

TEST(CsvParse, EmptyInput) {
  for (std::string_view text : {"", "\n", "\r\n  \n\t\n"}) {
    auto e = ErrorOf(text);
    EXPECT_EQ(e.name(), "empty_input");
  }
}

TEST(CsvParse, HeaderOnlyIsEmptyInput) {
  auto e = ErrorOf("t,theta_x,theta_y\r\n\r\n");
  EXPECT_EQ(e.name(), "empty_input");
  EXPECT_NE(e.message.find("no data rows"), std::string::npos) << e.message;
}

TEST(CsvParse, MissingHeader) {
  auto e = ErrorOf("1767225600,0.1,0.2\n1767225601,0.1,0.2\n");
  EXPECT_EQ(e.name(), "bad_header");
  EXPECT_EQ(e.message.rfind("line 1: missing column t, theta_x, theta_y", 0), 0u) << e.message;
}

TEST(CsvParse, HeaderErrorNamesItsPhysicalLine) {
  auto e = ErrorOf("\n\nt,theta_x\n1,2\n");
  EXPECT_EQ(e.name(), "bad_header");
  EXPECT_EQ(e.message.rfind("line 3: missing column theta_y", 0), 0u) << e.message;
}

TEST(CsvParse, BadRowNamesPhysicalLineCountingBlankLines) {
  // Lines: 1 header, 2 ok, 3 blank, 4 ok, 5 blank (CRLF), 6 bad.
  auto e = ErrorOf("t,theta_x,theta_y\r\n1,0,0\r\n\r\n2,0,0\r\n\r\n3,0.1.2,0\r\n4,0,0\r\n");
  EXPECT_EQ(e.name(), "bad_row");
  EXPECT_EQ(e.message, "line 6: bad number in column theta_x: '0.1.2'");
}

TEST(CsvParse, BadRowReasons) {
  EXPECT_EQ(ErrorOf("t,theta_x,theta_y\n1,0,0\n2,0\n").message,
            "line 3: too few fields: 2 where the header has 3 (missing column theta_y)");
  EXPECT_EQ(ErrorOf("t,theta_x,theta_y\n1,0,0,9\n").message,
            "line 2: too many fields: 4 where the header has 3");
  EXPECT_EQ(ErrorOf("t,theta_x,theta_y\n1,0,NaN\n").message,
            "line 2: non-finite value in column theta_y: 'NaN'");
  EXPECT_EQ(ErrorOf("t,theta_x,theta_y\n1,0,-infinity\n").message,
            "line 2: non-finite value in column theta_y: '-infinity'");
}

TEST(CsvParse, UnsortedNamesBothLines) {
  auto e = ErrorOf("t,theta_x,theta_y\n1,0,0\n2,0,0\n\n2,0,0\n");
  EXPECT_EQ(e.name(), "unsorted");
  EXPECT_EQ(e.message.rfind("line 5: t = 2 is not after t = 2 on line 3", 0), 0u) << e.message;
  EXPECT_EQ(ErrorOf("t,theta_x,theta_y\n5,0,0\n4,0,0\n").name(), "unsorted");
}

TEST(CsvFormat, HeaderAndFixedPrecision) {
  core::Series s;
  s.push_back(1767225600.5, -0.4109, 1.0 / 3.0);
  EXPECT_EQ(FormatSamplesCsv(s), "t,theta_x,theta_y\n1767225600.500000,-0.410900000,0.333333333\n");
  EXPECT_EQ(FormatSamplesCsv(core::Series{}), "t,theta_x,theta_y\n");
}

TEST(CsvFormat, RoundTripExactAtMicrosecondAndNanodegree) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> dt(0.05, 2.0), angle(-3.0, 3.0);
  core::Series s;
  double t = 1767225600.0;
  for (int i = 0; i < 20000; ++i) {
    t += dt(rng);
    s.push_back(t, angle(rng), angle(rng));
  }
  auto r = ParseSamplesCsv(FormatSamplesCsv(s));
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    ASSERT_NEAR(r->t_s[i], s.t_s[i], kTimeRoundTripS) << i;
    ASSERT_NEAR(r->theta_x_deg[i], s.theta_x_deg[i], kAngleRoundTripDeg) << i;
    ASSERT_NEAR(r->theta_y_deg[i], s.theta_y_deg[i], kAngleRoundTripDeg) << i;
  }
  // Values already on the µs / 1e-9° grid survive exactly: Format∘Parse is
  // the identity on its own output.
  EXPECT_EQ(FormatSamplesCsv(*r), FormatSamplesCsv(s));
}

// FormatSamplesCsv's fast fixed-point writer must print exactly what
// std::to_chars(fixed) prints, ties and edge values included.
TEST(CsvFormat, SameTextAsToCharsFixed) {
  auto reference = [](const core::Series& s) {
    std::string out = "t,theta_x,theta_y\n";
    char buf[1100];
    for (std::size_t i = 0; i < s.size(); ++i) {
      char* p = buf;
      char* end = buf + sizeof buf;
      p = std::to_chars(p, end, s.t_s[i], std::chars_format::fixed, 6).ptr;
      *p++ = ',';
      p = std::to_chars(p, end, s.theta_x_deg[i], std::chars_format::fixed, 9).ptr;
      *p++ = ',';
      p = std::to_chars(p, end, s.theta_y_deg[i], std::chars_format::fixed, 9).ptr;
      *p++ = '\n';
      out.append(buf, p);
    }
    return out;
  };
  core::Series s;
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> t(1.6e9, 1.9e9), angle(-5.0, 5.0), wide(-1e4, 1e4);
  std::uniform_int_distribution<int> odd(-4000, 4000);
  for (int i = 0; i < 200000; ++i) {
    // Dyadic values k/2^n hit exact decimal ties at 6 and 9 decimals.
    const double tie6 = static_cast<double>(2 * odd(rng) + 1) / 128.0;
    const double tie9 = static_cast<double>(2 * odd(rng) + 1) / 1024.0;
    s.push_back(i % 3 == 0 ? tie6 : t(rng), i % 2 == 0 ? angle(rng) : tie9, wide(rng));
  }
  for (double v : {0.0, -0.0, -1e-12, 4e-10, 5e-10, 6e-10, 0.9999999995, -0.9999999995, 1e9, 9.2e9,
                   1e15, -3e18, 1e300, -1e-300, 4.5e12, 123456789.123456789}) {
    s.push_back(v, v, v);
  }
  const std::string got = FormatSamplesCsv(s), want = reference(s);
  // Compare line by line: gtest's diff of two 10 MB strings would not end.
  std::size_t pos = 0;
  while (pos < want.size()) {
    const std::size_t eol = want.find('\n', pos);
    ASSERT_EQ(got.substr(pos, eol + 1 - pos), want.substr(pos, eol + 1 - pos));
    pos = eol + 1;
  }
  EXPECT_EQ(got.size(), want.size());
}

TEST(CsvRead, FileAndMissingFile) {
  char path[] = "/tmp/servodrift_csv_test_XXXXXX";
  const int fd = mkstemp(path);
  ASSERT_GE(fd, 0);
  const std::string text = "t,theta_x,theta_y\n1,2,3\n";
  ASSERT_EQ(write(fd, text.data(), text.size()), static_cast<ssize_t>(text.size()));
  close(fd);
  auto r = ReadSamplesCsv(path);
  ASSERT_TRUE(r.ok()) << r.error().message;
  EXPECT_EQ(r->size(), 1u);
  std::remove(path);

  auto missing = ReadSamplesCsv("/nonexistent/dir/x.csv");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.error().name(), "io");
  EXPECT_NE(missing.error().message.find("/nonexistent/dir/x.csv"), std::string::npos);
}

// Parses `text` fed through a pipe as stdin: ReadSamplesCsv("-") takes the
// block-by-block path, whose blocks split lines anywhere.
core::Result<core::Series> ReadThroughStdin(const std::string& text) {
  int fds[2];
  if (pipe(fds) != 0) return core::Error{core::ErrorCode::kIo, "pipe failed"};
  const int saved = dup(0);
  dup2(fds[0], 0);
  close(fds[0]);
  std::thread writer([&] {
    std::size_t off = 0;
    while (off < text.size()) {
      const ssize_t n =
          write(fds[1], text.data() + off, std::min<std::size_t>(text.size() - off, 77777));
      if (n <= 0) break;
      off += static_cast<std::size_t>(n);
    }
    close(fds[1]);
  });
  auto r = ReadSamplesCsv("-");
  writer.join();
  dup2(saved, 0);
  close(saved);
  return r;
}

TEST(CsvRead, StdinInBlocksEqualsWholeText) {
  core::Series s;
  for (int i = 0; i < 300000; ++i) {  // ~13 MB: several 4 MiB blocks
    s.push_back(1767225600.0 + 0.1 * i, 2.0 * std::sin(1e-5 * i), -2.0 * std::cos(1e-5 * i));
  }
  std::string text = FormatSamplesCsv(s);
  // CRLF and a missing final newline, to cross block edges in every form.
  std::string crlf;
  for (char c : text) {
    if (c == '\n') crlf += '\r';
    crlf += c;
  }
  crlf.pop_back();
  crlf.pop_back();
  auto piped = ReadThroughStdin(crlf);
  ASSERT_TRUE(piped.ok()) << piped.error().message;
  auto whole = ParseSamplesCsv(crlf);
  ASSERT_TRUE(whole.ok()) << whole.error().message;
  EXPECT_EQ(piped->t_s, whole->t_s);
  EXPECT_EQ(piped->theta_x_deg, whole->theta_x_deg);
  EXPECT_EQ(piped->theta_y_deg, whole->theta_y_deg);
  EXPECT_EQ(piped->size(), s.size());
}

TEST(CsvRead, StdinErrorLineNumberAcrossBlocks) {
  std::string text = "t,theta_x,theta_y\n";
  for (int i = 0; i < 200000; ++i) {
    text += std::to_string(i) + ".000000,0.123456789,-0.987654321\n";
    if (i == 150000) text += "\n";  // a blank line still counts
  }
  text += "200000,0.1,oops\n";
  auto r = ReadThroughStdin(text);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().name(), "bad_row");
  // header + 200000 rows + 1 blank line, then the bad row.
  EXPECT_EQ(r.error().message, "line 200003: bad number in column theta_y: 'oops'");
  EXPECT_EQ(ReadThroughStdin("").error().name(), "empty_input");
}

// 3 days at 10 Hz, the size `servodrift fit` must take in well under 1 s.
// Correctness at full scale (speed is measured by tests/bench/csv_bench.cc,
// not asserted here: timed unit tests flake on a shared machine).
TEST(CsvScale, ThreeDaysAtTenHertzRoundTrips) {
  core::Series s;
  const std::size_t n = 3 * 86400 * 10;
  s.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double t = 1767225600.0 + 0.1 * static_cast<double>(i);
    s.push_back(t, 2.0 * std::sin(7.29e-5 * 0.1 * static_cast<double>(i)),
                2.0 * std::cos(7.29e-5 * 0.1 * static_cast<double>(i)));
  }
  const std::string text = FormatSamplesCsv(s);
  auto r = ParseSamplesCsv(text);
  ASSERT_TRUE(r.ok()) << r.error().message;
  ASSERT_EQ(r->size(), n);
  for (std::size_t i = 0; i < n; i += 99991) {
    EXPECT_NEAR(r->t_s[i], s.t_s[i], kTimeDigitS);
    EXPECT_NEAR(r->theta_x_deg[i], s.theta_x_deg[i], kAngleDigitDeg);
    EXPECT_NEAR(r->theta_y_deg[i], s.theta_y_deg[i], kAngleDigitDeg);
  }
}

}  // namespace
}  // namespace servodrift::server
