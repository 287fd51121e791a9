// Table frames: the text lines a servo table's controller emits on a serial
// line or in UDP datagrams (`servodrift feed --serial / --udp`, or a file with
// --frame-* options), read into samples. Pure functions: no I/O, no clock
// (the receive time is passed in).
//
// A frame is one line (the LF, or CR LF, already removed):
//
//   [BODY][*CHECKSUM]      BODY = FIELD DELIM FIELD DELIM ...
//
//  - Fields are named by FrameFormat::columns in order: `t` (the sample
//    time), `x` (θx) and `y` (θy) — `theta_x`, `theta_y` are accepted too —
//    and `_` for a field that is ignored (a sentence tag, a third axis, a
//    status word). A frame must have exactly as many fields as there are
//    columns.
//  - tag (optional): the first field must equal it (e.g. `$ANG`); a frame
//    with another first field is another sentence of the same bus, skipped
//    and counted (FrameFault::kOtherTag), not an error of the table.
//  - Numbers: std::from_chars decimal or exponent notation, one leading '+'
//    allowed, spaces around a field ignored. nan/inf and values out of
//    double range are refused (kNonFinite).
//  - Angles are converted to degrees (angle_unit: ×1, ×180/π, ×1/3600); the time to Unix seconds
//  UTC (time_unit s, ms or
//    µs). time_source kWall ignores any t field and stamps the frame with
//    the receive time passed in (for tables that send no time). The unit
//    names are wire/csv.h's (ParseAngleUnit).
//  - Checksums (after the last '*', hex digits, either case, trailing
//    spaces allowed):
//      kNmea   `*HH`: XOR of the bytes of BODY after a leading '$' or '!'
//              (NMEA 0183: `$ANG,1,2*hh`, the XOR of "ANG,1,2").
//      kXor8   `*HH`: XOR of every byte of BODY.
//      kCrc16  `*HHHH`: CRC-16/CCITT-FALSE of BODY (poly 0x1021, init
//              0xFFFF, no reflection, no final XOR; "123456789" → 29B1).
//      kCrc16Modbus `*HHHH`: CRC-16/MODBUS of BODY (poly 0xA001 reflected,
//              init 0xFFFF; "123456789" → 4B37).
//    A frame whose checksum is missing or wrong is refused (kChecksum):
//    never sent. The checksum is checked before the tag, so a corrupted
//    frame of any sentence is kChecksum.
//  - Over-long lines are the reader's to bound (max_line_bytes); ParseFrame
//    refuses a line longer than that too (kTooLong).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/result.h"
#include "wire/csv.h"  // AngleUnit
#include "wire/sample.h"

namespace servodrift::server {

enum class FrameDelim { kAuto, kComma, kSemicolon, kTab, kSpace };
enum class FrameChecksum { kNone, kNmea, kXor8, kCrc16, kCrc16Modbus };
enum class FrameTimeUnit { kS, kMs, kUs };
enum class FrameTimeSource { kFrame, kWall };

// Bounds of FrameFormat::max_line_bytes.
inline constexpr std::size_t kMinFrameLineBytes = 64;
inline constexpr std::size_t kMaxFrameLineBytes = 65536;

struct FrameFormat {
  // Column roles in field order; at most 64 columns.
  enum class Column { kT, kX, kY, kIgnored };
  std::vector<Column> columns = {Column::kT, Column::kX, Column::kY};
  // kAuto: per frame, ',' if the body holds one, else ';', else tab, else
  // runs of spaces/tabs. kSpace: runs of spaces and tabs (leading and
  // trailing ones ignored).
  FrameDelim delim = FrameDelim::kAuto;
  AngleUnit angle_unit = AngleUnit::kDeg;
  FrameTimeUnit time_unit = FrameTimeUnit::kS;
  FrameTimeSource time_source = FrameTimeSource::kFrame;
  FrameChecksum checksum = FrameChecksum::kNone;
  std::string tag;  // non-empty: the first field must equal it
  std::size_t max_line_bytes = 4096;
};

// The frame options as the command line gives them (empty: the default).
struct FrameFormatText {
  std::string columns;      // "t,x,y"; names t, x, y, theta_x, theta_y, _
  std::string delim;        // "," ";" "tab" (or a TAB) "space" (or " ") "auto"
  std::string angle_unit;   // deg rad arcsec
  std::string time_unit;    // s ms us
  std::string time_source;  // frame wall
  std::string checksum;     // none nmea xor8 crc16 crc16-modbus
  std::string tag;
  std::size_t max_line_bytes = 4096;
};

// Validates and converts. Error "usage" naming the option and the valid
// values: an unknown column name, a column given twice, no x or y, no t
// (unless time_source is wall), more than 64 columns, a tag without a `_`
// first column, max_line_bytes outside [64, 65536], an unknown value.
core::Result<FrameFormat> ParseFrameFormat(const FrameFormatText& text);

// Why a frame was not taken. kOtherTag is not an error of the table.
enum class FrameFault {
  kNone,
  kChecksum,    // missing or wrong checksum
  kFieldCount,  // not as many fields as columns
  kNumber,      // a t, x or y field is not a number
  kNonFinite,   // nan, inf, or out of double range
  kTooLong,     // longer than max_line_bytes
  kOtherTag,    // first field is not the tag
};
inline constexpr std::size_t kFrameFaultCount = 7;
// "checksum", "field_count", "number", "non_finite", "too_long", "other_tag".
const char* FrameFaultName(FrameFault f);

struct FrameOutcome {
  FrameFault fault = FrameFault::kNone;
  Sample sample;        // when fault == kNone: t Unix s, angles in degrees
  std::string message;  // otherwise: what was wrong, naming the field
  bool ok() const { return fault == FrameFault::kNone; }
};

// Parses one frame (no newline; a trailing CR is ignored). receive_time_s is
// the sample time when format.time_source is kWall. A blank line is
// kFieldCount.
FrameOutcome ParseFrame(std::string_view line, const FrameFormat& format,
                        double receive_time_s = 0);

// The checksums over `body` (see the top comment).
std::uint8_t FrameXor8(std::string_view body);
std::uint16_t FrameCrc16Ccitt(std::string_view body);
std::uint16_t FrameCrc16Modbus(std::string_view body);

// Counts of what a table source read (FrameLineSource and its kinds).
struct FrameStats {
  std::int64_t lines = 0;                               // non-blank lines read
  std::int64_t frames = 0;                              // frames taken as samples
  std::array<std::int64_t, kFrameFaultCount> faults{};  // by FrameFault
  // UDP only.
  std::int64_t datagrams = 0;
  std::int64_t dropped = 0;  // datagrams the kernel dropped: the socket buffer was full
  // Frames whose t (to 1 µs) is older than the newest seen, or equal to one
  // of the last 4096 seen (duplicates; the service stores each sample once).
  std::int64_t out_of_order = 0;
  std::int64_t duplicates = 0;
  // Serial only: the device was lost and opened again.
  std::int64_t reopens = 0;

  std::int64_t bad() const;  // faults other than kOtherTag
};

// "frames 12, bad 2 (checksum 1, field_count 1), datagrams 5, ..." — only
// the counts that apply (udp: datagrams, dropped, out of order, duplicates;
// serial: reopens).
std::string FormatFrameStats(const FrameStats& s, bool udp, bool serial);

}  // namespace servodrift::server
