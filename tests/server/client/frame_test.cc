// Table frames (client/frame.h): the format options and ParseFrame, as a
// table of good and bad frames, and the checksums against their published
// check values.
#include "client/frame.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "support/frame_format.h"

namespace servodrift::server {
namespace {

using test_support::Fmt;

constexpr double kTol = 1e-12;  // relative: the conversions are one multiply

FrameFormat Format(FrameFormatText text) {
  auto f = ParseFrameFormat(text);
  EXPECT_TRUE(f.ok()) << f.error().message;
  return f.ok() ? *f : FrameFormat{};
}

TEST(FrameChecksum, PublishedCheckValues) {
  // The CRC catalogue's check input "123456789".
  EXPECT_EQ(FrameCrc16Ccitt("123456789"), 0x29B1);
  EXPECT_EQ(FrameCrc16Modbus("123456789"), 0x4B37);
  // NMEA 0183's classic example sentence.
  EXPECT_EQ(FrameXor8("GPGLL,5300.97914,N,00259.98174,E,125926,A"), 0x28);
}

TEST(FrameFormatOptions, DefaultsAndErrors) {
  const FrameFormat d = Format({});
  ASSERT_EQ(d.columns.size(), 3u);
  EXPECT_EQ(d.columns[0], FrameFormat::Column::kT);
  EXPECT_EQ(d.delim, FrameDelim::kAuto);
  EXPECT_EQ(d.checksum, FrameChecksum::kNone);

  const auto err = [](FrameFormatText t) {
    auto f = ParseFrameFormat(t);
    EXPECT_FALSE(f.ok());
    return f.ok() ? std::string() : f.error().message;
  };
  EXPECT_NE(err(Fmt("columns=t,x,z")).find("unknown column 'z'"), std::string::npos);
  EXPECT_NE(err(Fmt("columns=t,x,x,y")).find("given twice"), std::string::npos);
  EXPECT_NE(err(Fmt("columns=t,x")).find("needs an x and a y"), std::string::npos);
  EXPECT_NE(err(Fmt("columns=x,y")).find("--frame-time-source wall"), std::string::npos);
  EXPECT_TRUE(ParseFrameFormat(Fmt("columns=x,y|time_source=wall")).ok());
  EXPECT_NE(err(Fmt("delim=:")).find("--frame-delim"), std::string::npos);
  EXPECT_NE(err(Fmt("angle_unit=grad")).find("deg, rad or arcsec"), std::string::npos);
  EXPECT_NE(err(Fmt("time_unit=ns")).find("s, ms or us"), std::string::npos);
  EXPECT_NE(err(Fmt("checksum=md5")).find("nmea"), std::string::npos);
  EXPECT_NE(err(Fmt("tag=$ANG")).find("must be '_'"), std::string::npos);
  EXPECT_NE(err(Fmt("max_line_bytes=10")).find("64..65536"), std::string::npos);
  EXPECT_NE(err(Fmt("max_line_bytes=1048576")).find("64..65536"), std::string::npos);
}

struct Case {
  const char* what;
  FrameFormatText format;
  std::string line;
  FrameFault fault;
  double t = 0, x = 0, y = 0;  // when kNone
  const char* message = "";    // a substring of the message, when a fault
};

class FrameTable : public ::testing::TestWithParam<Case> {};

TEST_P(FrameTable, Parses) {
  const Case& c = GetParam();
  const FrameFormat f = Format(c.format);
  const FrameOutcome o = ParseFrame(c.line, f, /*receive_time_s=*/1.8e9);
  ASSERT_EQ(o.fault, c.fault) << c.what << ": " << o.message;
  if (c.fault == FrameFault::kNone) {
    EXPECT_NEAR(o.sample.t_s, c.t, std::abs(c.t) * kTol) << c.what;
    EXPECT_NEAR(o.sample.theta_x_deg, c.x, std::abs(c.x) * kTol + 1e-300) << c.what;
    EXPECT_NEAR(o.sample.theta_y_deg, c.y, std::abs(c.y) * kTol + 1e-300) << c.what;
  } else {
    EXPECT_NE(o.message.find(c.message), std::string::npos) << c.what << ": " << o.message;
  }
}

constexpr double kPi = 3.14159265358979323846;

INSTANTIATE_TEST_SUITE_P(
    Frames, FrameTable,
    ::testing::Values(
        Case{"plain t,x,y",
             {},
             "1700000000.5,1.25,-0.5",
             FrameFault::kNone,
             1700000000.5,
             1.25,
             -0.5},
        Case{"CR LF and spaces", {}, " 1700000000 , 1 , 2 \r", FrameFault::kNone, 1.7e9, 1, 2},
        Case{"leading plus", {}, "+1700000000,+1,-2", FrameFault::kNone, 1.7e9, 1, -2},
        Case{"column order and ignored fields", Fmt("columns=x,_,y,t"), "3,status,4,1700000000",
             FrameFault::kNone, 1.7e9, 3, 4},
        Case{"semicolon (auto)", {}, "1700000000;1;2", FrameFault::kNone, 1.7e9, 1, 2},
        Case{"tab (auto)", {}, "1700000000\t1\t2", FrameFault::kNone, 1.7e9, 1, 2},
        Case{"spaces (auto)", {}, "  1700000000   1  2  ", FrameFault::kNone, 1.7e9, 1, 2},
        Case{"space delimiter given", Fmt("delim=space"), "1700000000 \t 1 2", FrameFault::kNone,
             1.7e9, 1, 2},
        Case{"comma delimiter given: spaces are not separators", Fmt("delim=,"), "1700000000 1 2",
             FrameFault::kFieldCount, 0, 0, 0, "expected 3 fields, got 1"},
        Case{"radians", Fmt("angle_unit=rad"), "1700000000,1,-0.5", FrameFault::kNone, 1.7e9,
             180 / kPi, -90 / kPi},
        Case{"arcseconds", Fmt("angle_unit=arcsec"), "1700000000,3600,-36", FrameFault::kNone,
             1.7e9, 1, -0.01},
        Case{"milliseconds", Fmt("time_unit=ms"), "1700000000123,1,2", FrameFault::kNone,
             1700000000.123, 1, 2},
        Case{"microseconds", Fmt("time_unit=us"), "1700000000123456,1,2", FrameFault::kNone,
             1700000000.123456, 1, 2},
        Case{"wall time: no t column", Fmt("columns=x,y|time_source=wall"), "1,2",
             FrameFault::kNone, 1.8e9, 1, 2},
        Case{"wall time: t column ignored", Fmt("time_source=wall"), "123.456,1,2",
             FrameFault::kNone, 1.8e9, 1, 2},
        Case{"NMEA frame with tag", Fmt("columns=_,_,x,y|time_source=wall|checksum=nmea|tag=$ANG"),
             "$ANG,123.456,12.3456,-0.1234*53", FrameFault::kNone, 1.8e9, 12.3456, -0.1234},
        Case{"NMEA checksum lower case hex", Fmt("columns=_,t,x,y|checksum=nmea"),
             "$ANG,1700000000,1,2*" +
                 [] {
                   char b[4];
                   std::snprintf(b, sizeof b, "%02x", FrameXor8("ANG,1700000000,1,2"));
                   return std::string(b);
                 }(),
             FrameFault::kNone, 1.7e9, 1, 2},
        Case{"NMEA bad checksum", Fmt("columns=_,_,x,y|time_source=wall|checksum=nmea"),
             "$ANG,123.456,12.3456,-0.1234*5C", FrameFault::kChecksum, 0, 0, 0,
             "checksum 5C does not match the frame's 53"},
        Case{"NMEA checksum missing", Fmt("checksum=nmea"), "1700000000,1,2", FrameFault::kChecksum,
             0, 0, 0, "no checksum"},
        Case{"NMEA checksum not hex", Fmt("checksum=nmea"), "1700000000,1,2*G1",
             FrameFault::kChecksum, 0, 0, 0, "2 hex digits"},
        Case{"xor8 covers the '$'", Fmt("columns=_,t,x,y|checksum=xor8"),
             "$A,1700000000,1,2*" +
                 [] {
                   char b[4];
                   std::snprintf(b, sizeof b, "%02X", FrameXor8("$A,1700000000,1,2"));
                   return std::string(b);
                 }(),
             FrameFault::kNone, 1.7e9, 1, 2},
        Case{"crc16", Fmt("checksum=crc16"),
             "1700000000,1,2*" +
                 [] {
                   char b[8];
                   std::snprintf(b, sizeof b, "%04X", FrameCrc16Ccitt("1700000000,1,2"));
                   return std::string(b);
                 }(),
             FrameFault::kNone, 1.7e9, 1, 2},
        Case{"crc16 wrong", Fmt("checksum=crc16"), "1700000000,1,2*0000", FrameFault::kChecksum, 0,
             0, 0, "does not match"},
        Case{"crc16 needs four digits", Fmt("checksum=crc16"), "1700000000,1,2*AB",
             FrameFault::kChecksum, 0, 0, 0, "4 hex digits"},
        Case{"crc16-modbus", Fmt("checksum=crc16-modbus"),
             "1700000000,1,2*" +
                 [] {
                   char b[8];
                   std::snprintf(b, sizeof b, "%04X", FrameCrc16Modbus("1700000000,1,2"));
                   return std::string(b);
                 }(),
             FrameFault::kNone, 1.7e9, 1, 2},
        Case{"another sentence", Fmt("columns=_,t,x,y|tag=$ANG"), "$STS,1,2,3",
             FrameFault::kOtherTag, 0, 0, 0, "not a $ANG frame"},
        Case{"too few fields",
             {},
             "1700000000,1",
             FrameFault::kFieldCount,
             0,
             0,
             0,
             "expected 3 fields, got 2"},
        Case{"too many fields",
             {},
             "1700000000,1,2,3",
             FrameFault::kFieldCount,
             0,
             0,
             0,
             "expected 3 fields, got 4"},
        Case{"blank", {}, "   ", FrameFault::kFieldCount, 0, 0, 0, "got 0"},
        Case{"non-numeric angle",
             {},
             "1700000000,abc,2",
             FrameFault::kNumber,
             0,
             0,
             0,
             "field 2 (x) 'abc' is not a number"},
        Case{"trailing junk",
             {},
             "1700000000,1.5deg,2",
             FrameFault::kNumber,
             0,
             0,
             0,
             "field 2 (x)"},
        Case{"empty field", {}, "1700000000,,2", FrameFault::kNumber, 0, 0, 0, "field 2 (x)"},
        Case{"lone plus", {}, "1700000000,+,2", FrameFault::kNumber, 0, 0, 0, "field 2"},
        Case{"NaN",
             {},
             "1700000000,nan,2",
             FrameFault::kNonFinite,
             0,
             0,
             0,
             "field 2 (x) 'nan' is not a finite number"},
        Case{"inf", {}, "1700000000,1,-inf", FrameFault::kNonFinite, 0, 0, 0, "field 3 (y)"},
        Case{"out of range", {}, "1e999,1,2", FrameFault::kNonFinite, 0, 0, 0, "field 1 (t)"},
        Case{"huge line", Fmt("max_line_bytes=64"), std::string(65, '1'), FrameFault::kTooLong, 0,
             0, 0, "frame longer than 64 bytes"}));

}  // namespace
}  // namespace servodrift::server
