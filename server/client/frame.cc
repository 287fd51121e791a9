// Table frames (see client/frame.h).
#include "client/frame.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <system_error>

namespace servodrift::server {
namespace {

core::Error Usage(std::string message) {
  return core::Error{core::ErrorCode::kUsage, std::move(message)};
}

std::string_view Trim(std::string_view s) {
  const std::size_t a = s.find_first_not_of(" \t");
  if (a == std::string_view::npos) return {};
  const std::size_t b = s.find_last_not_of(" \t");
  return s.substr(a, b - a + 1);
}

int HexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// `digits` hex digits, exactly; -1 otherwise.
long ParseHex(std::string_view s, std::size_t digits) {
  if (s.size() != digits) return -1;
  long v = 0;
  for (char c : s) {
    const int d = HexDigit(c);
    if (d < 0) return -1;
    v = v * 16 + d;
  }
  return v;
}

std::string Hex(unsigned v, int digits) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "%0*X", digits, v);
  return buf;
}

// Splits `body` into fields per `delim`.
void Split(std::string_view body, FrameDelim delim, std::vector<std::string_view>& out) {
  out.clear();
  if (delim == FrameDelim::kAuto) {
    if (body.find(',') != std::string_view::npos) {
      delim = FrameDelim::kComma;
    } else if (body.find(';') != std::string_view::npos) {
      delim = FrameDelim::kSemicolon;
    } else if (body.find('\t') != std::string_view::npos) {
      delim = FrameDelim::kTab;
    } else {
      delim = FrameDelim::kSpace;
    }
  }
  if (delim == FrameDelim::kSpace) {
    std::size_t i = 0;
    while (true) {
      i = body.find_first_not_of(" \t", i);
      if (i == std::string_view::npos) return;
      const std::size_t e = body.find_first_of(" \t", i);
      out.push_back(body.substr(i, e == std::string_view::npos ? e : e - i));
      if (e == std::string_view::npos) return;
      i = e;
    }
  }
  const char d = delim == FrameDelim::kComma ? ',' : delim == FrameDelim::kSemicolon ? ';' : '\t';
  std::size_t start = 0;
  while (true) {
    const std::size_t e = body.find(d, start);
    out.push_back(Trim(body.substr(start, e == std::string_view::npos ? e : e - start)));
    if (e == std::string_view::npos) return;
    start = e + 1;
  }
}

FrameOutcome Fault(FrameFault f, std::string message) {
  FrameOutcome o;
  o.fault = f;
  o.message = std::move(message);
  return o;
}

// Degrees per one unit of u (the factors of wire/csv.cc's record reader).
double DegreesPer(AngleUnit u) {
  switch (u) {
    case AngleUnit::kRad:
      return 180.0 / 3.14159265358979323846;
    case AngleUnit::kArcsec:
      return 1.0 / 3600.0;
    case AngleUnit::kDeg:
      break;
  }
  return 1.0;
}

const char* ColumnName(FrameFormat::Column c) {
  switch (c) {
    case FrameFormat::Column::kT:
      return "t";
    case FrameFormat::Column::kX:
      return "x";
    case FrameFormat::Column::kY:
      return "y";
    case FrameFormat::Column::kIgnored:
      break;
  }
  return "_";
}

}  // namespace

core::Result<FrameFormat> ParseFrameFormat(const FrameFormatText& text) {
  FrameFormat f;
  if (!text.columns.empty()) {
    f.columns.clear();
    bool seen[3] = {false, false, false};
    std::vector<std::string_view> names;
    Split(text.columns, FrameDelim::kComma, names);
    if (names.size() > 64) return Usage("--frame-columns: at most 64 columns");
    for (std::string_view n : names) {
      FrameFormat::Column c;
      if (n == "t") {
        c = FrameFormat::Column::kT;
      } else if (n == "x" || n == "theta_x") {
        c = FrameFormat::Column::kX;
      } else if (n == "y" || n == "theta_y") {
        c = FrameFormat::Column::kY;
      } else if (n == "_") {
        c = FrameFormat::Column::kIgnored;
      } else {
        return Usage("--frame-columns: unknown column '" + std::string(n) +
                     "' (names: t, x, y, theta_x, theta_y, _ for a field to ignore)");
      }
      if (c != FrameFormat::Column::kIgnored) {
        bool& s = seen[static_cast<int>(c)];
        if (s) return Usage("--frame-columns: column '" + std::string(n) + "' given twice");
        s = true;
      }
      f.columns.push_back(c);
    }
  }
  auto has = [&](FrameFormat::Column c) {
    for (FrameFormat::Column x : f.columns)
      if (x == c) return true;
    return false;
  };

  if (text.delim.empty() || text.delim == "auto") {
    f.delim = FrameDelim::kAuto;
  } else if (text.delim == ",") {
    f.delim = FrameDelim::kComma;
  } else if (text.delim == ";") {
    f.delim = FrameDelim::kSemicolon;
  } else if (text.delim == "tab" || text.delim == "\t") {
    f.delim = FrameDelim::kTab;
  } else if (text.delim == "space" || text.delim == " ") {
    f.delim = FrameDelim::kSpace;
  } else {
    return Usage("--frame-delim '" + text.delim + "': expected ',', ';', tab, space or auto");
  }

  if (!text.angle_unit.empty()) {
    auto u = ParseAngleUnit(text.angle_unit);
    if (!u) return Usage("--frame-angle-unit: " + u.error().message);
    f.angle_unit = *u;
  }

  if (text.time_unit.empty() || text.time_unit == "s") {
    f.time_unit = FrameTimeUnit::kS;
  } else if (text.time_unit == "ms") {
    f.time_unit = FrameTimeUnit::kMs;
  } else if (text.time_unit == "us") {
    f.time_unit = FrameTimeUnit::kUs;
  } else {
    return Usage("--frame-time-unit '" + text.time_unit + "': expected s, ms or us");
  }

  if (text.time_source.empty() || text.time_source == "frame") {
    f.time_source = FrameTimeSource::kFrame;
  } else if (text.time_source == "wall") {
    f.time_source = FrameTimeSource::kWall;
  } else {
    return Usage("--frame-time-source '" + text.time_source + "': expected frame or wall");
  }

  if (text.checksum.empty() || text.checksum == "none") {
    f.checksum = FrameChecksum::kNone;
  } else if (text.checksum == "nmea") {
    f.checksum = FrameChecksum::kNmea;
  } else if (text.checksum == "xor8") {
    f.checksum = FrameChecksum::kXor8;
  } else if (text.checksum == "crc16") {
    f.checksum = FrameChecksum::kCrc16;
  } else if (text.checksum == "crc16-modbus") {
    f.checksum = FrameChecksum::kCrc16Modbus;
  } else {
    return Usage("--frame-checksum '" + text.checksum +
                 "': expected none, nmea, xor8, crc16 or crc16-modbus");
  }

  f.tag = text.tag;
  if (!f.tag.empty() && f.columns.front() != FrameFormat::Column::kIgnored) {
    return Usage("--frame-tag: the first of --frame-columns must be '_' (the tag's field)");
  }
  if (text.max_line_bytes < kMinFrameLineBytes || text.max_line_bytes > kMaxFrameLineBytes) {
    return Usage("--frame-max-bytes: expected 64..65536");
  }
  f.max_line_bytes = text.max_line_bytes;

  if (!has(FrameFormat::Column::kX) || !has(FrameFormat::Column::kY))
    return Usage("--frame-columns: needs an x and a y column");
  if (!has(FrameFormat::Column::kT) && f.time_source != FrameTimeSource::kWall) {
    return Usage(
        "--frame-columns: needs a t column, or --frame-time-source wall for tables that send "
        "no time");
  }
  return f;
}

const char* FrameFaultName(FrameFault f) {
  switch (f) {
    case FrameFault::kChecksum:
      return "checksum";
    case FrameFault::kFieldCount:
      return "field_count";
    case FrameFault::kNumber:
      return "number";
    case FrameFault::kNonFinite:
      return "non_finite";
    case FrameFault::kTooLong:
      return "too_long";
    case FrameFault::kOtherTag:
      return "other_tag";
    case FrameFault::kNone:
      break;
  }
  return "none";
}

std::uint8_t FrameXor8(std::string_view body) {
  std::uint8_t x = 0;
  for (char c : body) x = static_cast<std::uint8_t>(x ^ static_cast<std::uint8_t>(c));
  return x;
}

std::uint16_t FrameCrc16Ccitt(std::string_view body) {
  std::uint16_t crc = 0xFFFF;
  for (char c : body) {
    crc = static_cast<std::uint16_t>(crc ^ (static_cast<std::uint8_t>(c) << 8));
    for (int i = 0; i < 8; ++i) {
      crc = (crc & 0x8000) != 0 ? static_cast<std::uint16_t>((crc << 1) ^ 0x1021)
                                : static_cast<std::uint16_t>(crc << 1);
    }
  }
  return crc;
}

std::uint16_t FrameCrc16Modbus(std::string_view body) {
  std::uint16_t crc = 0xFFFF;
  for (char c : body) {
    crc = static_cast<std::uint16_t>(crc ^ static_cast<std::uint8_t>(c));
    for (int i = 0; i < 8; ++i) {
      crc = (crc & 1) != 0 ? static_cast<std::uint16_t>((crc >> 1) ^ 0xA001)
                           : static_cast<std::uint16_t>(crc >> 1);
    }
  }
  return crc;
}

FrameOutcome ParseFrame(std::string_view line, const FrameFormat& format, double receive_time_s) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.size() > format.max_line_bytes) {
    return Fault(FrameFault::kTooLong,
                 "frame longer than " + std::to_string(format.max_line_bytes) + " bytes");
  }
  std::string_view body = line;
  if (format.checksum != FrameChecksum::kNone) {
    const std::size_t star = line.rfind('*');
    const bool wide =
        format.checksum == FrameChecksum::kCrc16 || format.checksum == FrameChecksum::kCrc16Modbus;
    const std::size_t digits = wide ? 4 : 2;
    if (star == std::string_view::npos) {
      return Fault(FrameFault::kChecksum, std::string("no checksum (expected *") +
                                              (wide ? "HHHH" : "HH") + " at the end)");
    }
    body = line.substr(0, star);
    const long given = ParseHex(Trim(line.substr(star + 1)), digits);
    if (given < 0) {
      return Fault(FrameFault::kChecksum, std::string("checksum is not ") + std::to_string(digits) +
                                              " hex digits after '*'");
    }
    unsigned want = 0;
    switch (format.checksum) {
      case FrameChecksum::kNmea: {
        std::string_view covered = body;
        if (!covered.empty() && (covered.front() == '$' || covered.front() == '!'))
          covered.remove_prefix(1);
        want = FrameXor8(covered);
        break;
      }
      case FrameChecksum::kXor8:
        want = FrameXor8(body);
        break;
      case FrameChecksum::kCrc16:
        want = FrameCrc16Ccitt(body);
        break;
      case FrameChecksum::kCrc16Modbus:
        want = FrameCrc16Modbus(body);
        break;
      case FrameChecksum::kNone:
        break;
    }
    if (static_cast<unsigned>(given) != want) {
      return Fault(FrameFault::kChecksum,
                   "checksum " + Hex(static_cast<unsigned>(given), static_cast<int>(digits)) +
                       " does not match the frame's " + Hex(want, static_cast<int>(digits)));
    }
  }
  std::vector<std::string_view> fields;
  fields.reserve(format.columns.size() + 1);
  Split(body, format.delim, fields);
  if (!format.tag.empty() && (fields.empty() || fields.front() != format.tag)) {
    return Fault(FrameFault::kOtherTag, "not a " + format.tag + " frame");
  }
  if (fields.size() != format.columns.size()) {
    return Fault(FrameFault::kFieldCount, "expected " + std::to_string(format.columns.size()) +
                                              " fields, got " + std::to_string(fields.size()));
  }
  double t = receive_time_s, x = 0, y = 0;
  const double angle_scale = DegreesPer(format.angle_unit);
  const double time_scale = format.time_unit == FrameTimeUnit::kMs   ? 1e-3
                            : format.time_unit == FrameTimeUnit::kUs ? 1e-6
                                                                     : 1.0;
  for (std::size_t i = 0; i < fields.size(); ++i) {
    const FrameFormat::Column c = format.columns[i];
    if (c == FrameFormat::Column::kIgnored) continue;
    if (c == FrameFormat::Column::kT && format.time_source == FrameTimeSource::kWall) continue;
    std::string_view f = fields[i];
    if (f.size() > 1 && f.front() == '+') f.remove_prefix(1);
    double v = 0;
    const auto [p, ec] = std::from_chars(f.data(), f.data() + f.size(), v);
    const std::string where = std::string("field ") + std::to_string(i + 1) + " (" + ColumnName(c) +
                              ") '" + std::string(fields[i].substr(0, 32)) + "'";
    if (f.empty() || p != f.data() + f.size() ||
        (ec != std::errc() && ec != std::errc::result_out_of_range)) {
      return Fault(FrameFault::kNumber, where + " is not a number");
    }
    if (ec == std::errc::result_out_of_range || !std::isfinite(v)) {
      return Fault(FrameFault::kNonFinite, where + " is not a finite number");
    }
    if (c == FrameFormat::Column::kT) {
      t = v * time_scale;
    } else if (c == FrameFormat::Column::kX) {
      x = v * angle_scale;
    } else {
      y = v * angle_scale;
    }
  }
  if (!std::isfinite(t) || !std::isfinite(x) || !std::isfinite(y)) {
    return Fault(FrameFault::kNonFinite, "a value is not finite after unit conversion");
  }
  FrameOutcome o;
  o.sample = Sample{t, x, y};
  return o;
}

std::int64_t FrameStats::bad() const {
  std::int64_t n = 0;
  for (std::size_t i = 0; i < kFrameFaultCount; ++i) {
    if (i != static_cast<std::size_t>(FrameFault::kOtherTag)) n += faults[i];
  }
  return n;
}

std::string FormatFrameStats(const FrameStats& s, bool udp, bool serial) {
  std::string out = "frames " + std::to_string(s.frames) + ", bad " + std::to_string(s.bad());
  if (s.bad() > 0) {
    std::string reasons;
    for (std::size_t i = 1; i < kFrameFaultCount; ++i) {
      const auto f = static_cast<FrameFault>(i);
      if (f == FrameFault::kOtherTag || s.faults[i] == 0) continue;
      if (!reasons.empty()) reasons += ", ";
      reasons += std::string(FrameFaultName(f)) + " " + std::to_string(s.faults[i]);
    }
    out += " (" + reasons + ")";
  }
  const std::int64_t other = s.faults[static_cast<std::size_t>(FrameFault::kOtherTag)];
  if (other > 0) out += ", other sentences " + std::to_string(other);
  if (udp) {
    out += ", datagrams " + std::to_string(s.datagrams) + ", dropped " + std::to_string(s.dropped) +
           ", out of order " + std::to_string(s.out_of_order) + ", duplicates " +
           std::to_string(s.duplicates);
  }
  if (serial) out += ", reopens " + std::to_string(s.reopens);
  return out;
}

}  // namespace servodrift::server
