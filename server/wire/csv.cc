// Sample CSV reading and writing (see wire/csv.h).
//
// Speed: the whole document is held in memory (one fread of the file's size,
// or 1 MiB blocks from stdin), lines are found with memchr, fields are parsed
// in place with std::from_chars (libstdc++ 12: fast_float), and the output
// vectors are reserved from a newline count, so a row costs no allocation.
// Formatting uses std::to_chars into a stack buffer.
#include "wire/csv.h"

#include <sys/mman.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <system_error>
#include <vector>

namespace servodrift::server {
namespace {

constexpr std::string_view kColT = "t";
constexpr std::string_view kColX = "theta_x";
constexpr std::string_view kColY = "theta_y";

bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

std::string_view Trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && IsSpace(s[b])) ++b;
  while (e > b && IsSpace(s[e - 1])) --e;
  return s.substr(b, e - b);
}

// Removes one pair of surrounding double quotes, as spreadsheets write them.
std::string_view Unquote(std::string_view s) {
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') return s.substr(1, s.size() - 2);
  return s;
}

bool IsBlank(std::string_view line) { return Trim(line).empty(); }

const char* ColumnName(const CsvColumns& cols, int index) {
  if (index == cols.t) return "t";
  if (index == cols.theta_x) return "theta_x";
  return "theta_y";
}

// Shortens a field for an error message.
std::string Quote(std::string_view field) {
  constexpr std::size_t kMax = 40;
  std::string q = "'";
  q.append(field.substr(0, kMax));
  if (field.size() > kMax) q.append("...");
  q.append("'");
  return q;
}

// Parses one numeric field (already trimmed). Accepts an optional leading
// '+', which std::from_chars does not. Returns an error reason or nullopt.
std::optional<std::string> ParseNumber(std::string_view field, const char* column, double& out) {
  if (field.empty()) return std::string("missing value in column ") + column;
  std::string_view digits = field;
  const bool plus = digits.front() == '+';
  if (plus) digits.remove_prefix(1);
  const char* first = digits.data();
  const char* last = digits.data() + digits.size();
  auto [ptr, ec] = std::from_chars(first, last, out, std::chars_format::general);
  if (ec == std::errc::result_out_of_range) {
    return std::string("number out of range in column ") + column + ": " + Quote(field);
  }
  if (ec != std::errc() || ptr != last || (plus && (digits.empty() || digits.front() == '-'))) {
    return std::string("bad number in column ") + column + ": " + Quote(field);
  }
  if (!std::isfinite(out)) {
    return std::string("non-finite value in column ") + column + ": " + Quote(field);
  }
  return std::nullopt;
}

std::string LineError(std::size_t line_no, std::string_view reason) {
  std::string m = "line ";
  m += std::to_string(line_no);
  m += ": ";
  m += reason;
  return m;
}

// Appends the shortest text that reads back exactly, for messages.
std::string Shortest(double v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

// Writes v in fixed notation with `decimals` (6 or 9) digits after the point,
// the same text std::to_chars(fixed, decimals) writes (tested), several times
// faster. The product v·10^decimals = prod + err is known exactly (fma gives
// the rounding error err), and rounded half-to-even to an integer:
// for prod < 2^52 the ulp of prod is ≤ 0.5, so d = prod − nearbyint(prod) is
// exact and |d + err| crosses 0.5 only when d = ±0.5 exactly, where the sign
// of err decides. Larger and non-finite values go to std::to_chars.
// Returns the end of the written text; [p, end) must hold 340 bytes.
char* WriteFixed(char* p, char* end, double v, int decimals) {
  const double scale = decimals == 6 ? 1e6 : 1e9;
  const std::uint64_t divisor = decimals == 6 ? 1000000u : 1000000000u;
  const double a = std::fabs(v);
  const double prod = a * scale;
  if (!(prod < 0x1p52)) return std::to_chars(p, end, v, std::chars_format::fixed, decimals).ptr;
  const double err = std::fma(a, scale, -prod);
  // nearbyint rounds ties to even (default mode), so an exact tie (err = 0)
  // is already right; only the sign of err can move a d = ±0.5 case.
  const double r = std::nearbyint(prod);
  const double d = prod - r;
  auto units = static_cast<std::uint64_t>(r);
  if (d == 0.5 && err > 0) ++units;
  if (d == -0.5 && err < 0) --units;
  if (std::signbit(v)) *p++ = '-';
  p = std::to_chars(p, end, units / divisor).ptr;
  *p++ = '.';
  std::uint64_t f = units % divisor;
  for (int i = decimals - 1; i >= 0; --i) {
    p[i] = static_cast<char>('0' + f % 10);
    f /= 10;
  }
  return p + decimals;
}

}  // namespace

core::Result<CsvColumns> ParseCsvHeader(std::string_view line) {
  return ParseCsvHeader(line, CsvColumnNames{}, ',');
}

core::Result<CsvColumns> ParseCsvHeader(std::string_view line, const CsvColumnNames& names,
                                        char delimiter) {
  // A UTF-8 byte-order mark, as some editors write, is not part of the name.
  if (line.substr(0, 3) == "\xEF\xBB\xBF") line.remove_prefix(3);
  if (delimiter == 0) {
    delimiter = line.find(',') != std::string_view::npos    ? ','
                : line.find(';') != std::string_view::npos  ? ';'
                : line.find('\t') != std::string_view::npos ? '\t'
                                                            : ',';
  }
  CsvColumns cols;
  cols.delimiter = delimiter;
  int index = 0;
  std::string duplicate;
  std::size_t pos = 0;
  while (true) {
    const std::size_t comma = line.find(delimiter, pos);
    const std::string_view name = Unquote(
        Trim(line.substr(pos, comma == std::string_view::npos ? line.size() - pos : comma - pos)));
    int* slot = nullptr;
    if (name == names.t) slot = &cols.t;
    if (name == names.theta_x) slot = &cols.theta_x;
    if (name == names.theta_y) slot = &cols.theta_y;
    if (slot != nullptr) {
      if (*slot >= 0 && duplicate.empty()) duplicate = std::string(name);
      *slot = index;
    }
    ++index;
    if (comma == std::string_view::npos) break;
    pos = comma + 1;
  }
  cols.count = index;
  if (!duplicate.empty()) {
    return core::Error{core::ErrorCode::kBadHeader,
                       "duplicate column '" + duplicate + "' in header"};
  }
  const bool default_names = names.t == kColT && names.theta_x == kColX && names.theta_y == kColY;
  std::string missing;
  for (auto [col, name] : {std::pair{cols.t, std::string_view(names.t)},
                           std::pair{cols.theta_x, std::string_view(names.theta_x)},
                           std::pair{cols.theta_y, std::string_view(names.theta_y)}}) {
    if (col >= 0) continue;
    if (!missing.empty()) missing += ", ";
    missing += name;
  }
  if (!missing.empty()) {
    std::string wanted = names.t + "," + names.theta_x + "," + names.theta_y;
    std::string m = "missing column " + missing + " (a header line naming " + wanted +
                    " is required; got " + Quote(Trim(line)) + ")";
    if (default_names) m += "; other column names: --columns t=NAME,theta_x=NAME,theta_y=NAME";
    return core::Error{core::ErrorCode::kBadHeader, m};
  }
  return cols;
}

core::Result<CsvColumnNames> ParseColumnMap(std::string_view spec) {
  CsvColumnNames names;
  std::size_t pos = 0;
  while (pos <= spec.size()) {
    const std::size_t comma = std::min(spec.find(',', pos), spec.size());
    const std::string_view item = Trim(spec.substr(pos, comma - pos));
    const std::size_t eq = item.find('=');
    if (eq == std::string_view::npos) {
      return core::Error{
          core::ErrorCode::kUsage,
          "column mapping " + Quote(item) + ": expected KEY=NAME (keys t, theta_x, theta_y)"};
    }
    const std::string_view key = Trim(item.substr(0, eq));
    const std::string_view name = Trim(item.substr(eq + 1));
    if (name.empty())
      return core::Error{core::ErrorCode::kUsage, "column mapping " + Quote(item) + ": empty name"};
    std::string* slot = key == kColT   ? &names.t
                        : key == kColX ? &names.theta_x
                        : key == kColY ? &names.theta_y
                                       : nullptr;
    if (slot == nullptr) {
      return core::Error{core::ErrorCode::kUsage, "column mapping " + Quote(item) +
                                                      ": unknown key " + Quote(key) +
                                                      " (keys t, theta_x, theta_y)"};
    }
    *slot = std::string(name);
    pos = comma + 1;
  }
  return names;
}

std::optional<std::string> ParseCsvSample(std::string_view line, const CsvColumns& cols,
                                          Sample& out) {
  int index = 0;
  int found = 0;
  std::size_t pos = 0;
  while (true) {
    const void* hit = std::memchr(line.data() + pos, cols.delimiter, line.size() - pos);
    const std::size_t end =
        hit == nullptr ? line.size()
                       : static_cast<std::size_t>(static_cast<const char*>(hit) - line.data());
    if (index == cols.t || index == cols.theta_x || index == cols.theta_y) {
      double* dst = index == cols.t         ? &out.t_s
                    : index == cols.theta_x ? &out.theta_x_deg
                                            : &out.theta_y_deg;
      const std::string_view field = Trim(line.substr(pos, end - pos));
      const std::string_view iso = Unquote(field);
      // An ISO date-time has '-' after its four year digits; a number never.
      if (cols.iso_time && index == cols.t && iso.size() >= 10 && iso[4] == '-') {
        const std::optional<double> t = ParseIsoTime(iso);
        if (!t) {
          return "bad ISO-8601 time in column t: " + Quote(field) +
                 " (expected YYYY-MM-DDThh:mm:ss[.fff][Z|+hh:mm])";
        }
        *dst = *t;
      } else if (auto err = ParseNumber(field, ColumnName(cols, index), *dst)) {
        return err;
      }
      ++found;
    }
    ++index;
    if (hit == nullptr) break;
    pos = end + 1;
  }
  if (index != cols.count) {
    std::string reason = index < cols.count ? "too few fields: " : "too many fields: ";
    reason += std::to_string(index);
    reason += " where the header has ";
    reason += std::to_string(cols.count);
    if (found < 3) {
      reason += " (missing column ";
      bool first = true;
      for (int c : {cols.t, cols.theta_x, cols.theta_y}) {
        if (c < index) continue;
        if (!first) reason += ", ";
        reason += ColumnName(cols, c);
        first = false;
      }
      reason += ")";
    }
    return reason;
  }
  return std::nullopt;
}

namespace {

// Calls on_line(line) for every non-blank line of `text` (whole lines; the
// last may lack its '\n'), counting physical lines in `line_no` (1-based, of
// the last line seen). Stops at, and returns, the first error.
template <class OnLine>
std::optional<core::Error> ForEachLine(std::string_view text, std::size_t& line_no,
                                       OnLine&& on_line) {
  const char* const data = text.data();
  const std::size_t size = text.size();
  std::size_t pos = 0;
  while (pos < size) {
    const void* hit = std::memchr(data + pos, '\n', size - pos);
    const std::size_t end =
        hit == nullptr ? size : static_cast<std::size_t>(static_cast<const char*>(hit) - data);
    const std::string_view line(data + pos, end - pos);
    pos = end + 1;
    ++line_no;
    if (line.empty() || IsBlank(line)) continue;
    if (auto err = on_line(line)) return err;
  }
  return std::nullopt;
}

// Opens `path` ('-': stdin) and parses it: a regular non-empty file mapped
// whole (pre-faulted: one system call instead of a page fault per 4 KiB, and
// no copy) and given to parse_text(std::string_view); anything unmappable
// (pipes) given to parse_stream(std::FILE*, const std::string& path).
template <class T, class ParseText, class ParseStream>
core::Result<T> ParseInput(const std::string& path, ParseText&& parse_text,
                           ParseStream&& parse_stream) {
  const bool is_stdin = path == "-";
  std::FILE* f = is_stdin ? stdin : std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    return core::Error{core::ErrorCode::kIo, "cannot open '" + path + "': " + std::strerror(errno)};
  }
  struct Closer {
    std::FILE* f;
    bool owned;
    ~Closer() {
      if (owned) std::fclose(f);
    }
  } closer{f, !is_stdin};
  if (is_stdin) std::clearerr(f);  // stdin may have been read to EOF before
  struct stat st {};
  if (::fstat(fileno(f), &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) {
    const auto size = static_cast<std::size_t>(st.st_size);
    void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fileno(f), 0);
    if (map != MAP_FAILED) {
      ::madvise(map, size, MADV_SEQUENTIAL);
      core::Result<T> parsed = parse_text(std::string_view(static_cast<const char*>(map), size));
      ::munmap(map, size);
      return parsed;
    }
  }
  return parse_stream(f, path);
}

// Incremental document parser: Feed() takes text made of whole lines (the
// final line of the input may lack its '\n'), so a stream can be parsed in
// blocks without holding the whole document.
class DocumentParser {
 public:
  // Returns the first error, or nullopt; after an error the parser is done.
  std::optional<core::Error> Feed(std::string_view text) {
    return ForEachLine(text, line_no_, [this](std::string_view line) { return Line(line); });
  }

  void Reserve(std::size_t rows) { series_.reserve(rows); }

  core::Result<core::Series> Finish() && {
    if (!have_header_) {
      return core::Error{core::ErrorCode::kEmptyInput, "no header and no data: the input is empty"};
    }
    if (series_.empty()) {
      return core::Error{core::ErrorCode::kEmptyInput,
                         "line " + std::to_string(header_line_) + ": header but no data rows"};
    }
    return std::move(series_);
  }

 private:
  std::optional<core::Error> Line(std::string_view line) {
    if (!have_header_) {
      auto header = ParseCsvHeader(line);
      if (!header)
        return core::Error{header.error().code, LineError(line_no_, header.error().message)};
      cols_ = *header;
      have_header_ = true;
      header_line_ = line_no_;
      return std::nullopt;
    }
    if (auto err = ParseCsvSample(line, cols_, sample_)) {
      return core::Error{core::ErrorCode::kBadRow, LineError(line_no_, *err)};
    }
    if (!series_.empty() && !(sample_.t_s > prev_t_)) {
      return core::Error{core::ErrorCode::kUnsorted,
                         LineError(line_no_, "t = " + Shortest(sample_.t_s) +
                                                 " is not after t = " + Shortest(prev_t_) +
                                                 " on line " + std::to_string(prev_line_) +
                                                 " (timestamps must strictly increase)")};
    }
    series_.push_back(sample_.t_s, sample_.theta_x_deg, sample_.theta_y_deg);
    prev_t_ = sample_.t_s;
    prev_line_ = line_no_;
    return std::nullopt;
  }

  bool have_header_ = false;
  CsvColumns cols_;
  std::size_t line_no_ = 0;  // physical, 1-based, of the last line seen
  std::size_t header_line_ = 0;
  std::size_t prev_line_ = 0;
  double prev_t_ = 0;
  Sample sample_;
  core::Series series_;
};

}  // namespace

core::Result<core::Series> ParseSamplesCsv(std::string_view text) {
  DocumentParser parser;
  // One row per line at most: reserving avoids every reallocation.
  parser.Reserve(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1);
  if (auto err = parser.Feed(text)) return *err;
  return std::move(parser).Finish();
}

core::Result<core::Series> ReadSamplesCsv(const std::string& path) {
  return ParseInput<core::Series>(
      path, ParseSamplesCsv,
      [](std::FILE* f, const std::string& name) -> core::Result<core::Series> {
        // Pipes (and anything unmappable): parse block by block, carrying the
        // incomplete last line over to the next block.
        std::size_t capacity = std::size_t{4} << 20;
        std::unique_ptr<char[]> buf = std::make_unique_for_overwrite<char[]>(capacity);
        DocumentParser parser;
        std::size_t used = 0;  // bytes in buf not yet parsed (a partial line)
        while (true) {
          if (used == capacity) {  // one line longer than the buffer
            auto bigger = std::make_unique_for_overwrite<char[]>(capacity * 2);
            std::memcpy(bigger.get(), buf.get(), used);
            buf = std::move(bigger);
            capacity *= 2;
          }
          const std::size_t n = std::fread(buf.get() + used, 1, capacity - used, f);
          if (n == 0) break;
          const std::string_view block(buf.get(), used + n);
          const std::size_t last_nl = block.rfind('\n');
          if (last_nl == std::string_view::npos) {
            used += n;
            continue;
          }
          if (auto err = parser.Feed(block.substr(0, last_nl + 1))) return *err;
          used = block.size() - (last_nl + 1);
          std::memmove(buf.get(), buf.get() + last_nl + 1, used);
        }
        if (std::ferror(f)) {
          return core::Error{core::ErrorCode::kIo,
                             "cannot read '" + name + "': " + std::strerror(errno)};
        }
        if (auto err = parser.Feed(std::string_view(buf.get(), used))) return *err;
        return std::move(parser).Finish();
      });
}

namespace {

// Days from 1970-01-01 to y-m-d in the proleptic Gregorian calendar
// (H. Hinnant, "chrono-Compatible Low-Level Date Algorithms", days_from_civil).
std::int64_t DaysFromCivil(std::int64_t y, unsigned m, unsigned d) {
  y -= m <= 2;
  const std::int64_t era = (y >= 0 ? y : y - 399) / 400;
  const auto yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m > 2 ? m - 3 : m + 9) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<std::int64_t>(doe) - 719468;
}

bool IsLeap(std::int64_t y) { return (y % 4 == 0 && y % 100 != 0) || y % 400 == 0; }

// Reads `n` decimal digits at s[pos]; false if any is not a digit.
bool Digits(std::string_view s, std::size_t pos, std::size_t n, int& out) {
  if (pos + n > s.size()) return false;
  out = 0;
  for (std::size_t i = pos; i < pos + n; ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
    out = out * 10 + (s[i] - '0');
  }
  return true;
}

}  // namespace

std::optional<double> ParseIsoTime(std::string_view f) {
  int year, month, day, hour, minute, second;
  if (!Digits(f, 0, 4, year) || f.size() < 19 || f[4] != '-' || !Digits(f, 5, 2, month) ||
      f[7] != '-' || !Digits(f, 8, 2, day) || (f[10] != 'T' && f[10] != 't' && f[10] != ' ') ||
      !Digits(f, 11, 2, hour) || f[13] != ':' || !Digits(f, 14, 2, minute) || f[16] != ':' ||
      !Digits(f, 17, 2, second)) {
    return std::nullopt;
  }
  static constexpr int kMonthDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  if (month < 1 || month > 12 || day < 1 ||
      day > kMonthDays[month - 1] + (month == 2 && IsLeap(year) ? 1 : 0) || hour > 23 ||
      minute > 59 || second > 59) {
    return std::nullopt;
  }
  std::size_t pos = 19;
  std::string_view fraction;
  if (pos < f.size() && (f[pos] == '.' || f[pos] == ',')) {
    const std::size_t begin = ++pos;
    while (pos < f.size() && f[pos] >= '0' && f[pos] <= '9') ++pos;
    fraction = f.substr(begin, pos - begin);
    if (fraction.empty() || fraction.size() > 9) return std::nullopt;
  }
  std::int64_t offset_s = 0;  // local time − UTC
  if (pos < f.size() && (f[pos] == 'Z' || f[pos] == 'z')) {
    ++pos;
  } else if (pos < f.size() && (f[pos] == '+' || f[pos] == '-')) {
    const int sign = f[pos] == '-' ? -1 : 1;
    int oh = 0, om = 0;
    if (!Digits(f, pos + 1, 2, oh)) return std::nullopt;
    pos += 3;
    if (pos < f.size() && f[pos] == ':') ++pos;
    if (pos < f.size()) {
      if (!Digits(f, pos, 2, om)) return std::nullopt;
      pos += 2;
    }
    if (oh > 23 || om > 59) return std::nullopt;
    offset_s = sign * (oh * 3600 + om * 60);
  }
  if (pos != f.size()) return std::nullopt;
  const std::int64_t secs =
      DaysFromCivil(year, static_cast<unsigned>(month), static_cast<unsigned>(day)) * 86400 +
      hour * 3600 + minute * 60 + second - offset_s;
  if (fraction.empty()) return static_cast<double>(secs);
  if (secs < 0) {  // before 1970: "-5" + ".25" would read as −5.25, not −4.75
    double frac = 0;
    std::from_chars(fraction.data(), fraction.data() + fraction.size(), frac);
    return static_cast<double>(secs) + frac * std::pow(10.0, -static_cast<double>(fraction.size()));
  }
  // The exact decimal "secs.fraction", correctly rounded once.
  char buf[48];
  char* p = std::to_chars(buf, buf + 24, secs).ptr;
  *p++ = '.';
  p = std::copy(fraction.begin(), fraction.end(), p);
  double out = 0;
  std::from_chars(buf, p, out);
  return out;
}

core::Result<AngleUnit> ParseAngleUnit(std::string_view name) {
  if (name == "deg") return AngleUnit::kDeg;
  if (name == "rad") return AngleUnit::kRad;
  if (name == "arcsec") return AngleUnit::kArcsec;
  return core::Error{core::ErrorCode::kUsage,
                     "angle unit " + Quote(name) + ": expected deg, rad or arcsec"};
}

const char* AngleUnitName(AngleUnit u) {
  switch (u) {
    case AngleUnit::kRad:
      return "rad";
    case AngleUnit::kArcsec:
      return "arcsec";
    case AngleUnit::kDeg:
      break;
  }
  return "deg";
}

std::optional<RadianSigns> LooksLikeRadians(const core::Series& s) {
  constexpr double kPi = 3.14159265358979323846;
  constexpr double kMaxRange = 0.35;
  constexpr double kNoiseFloorArcsec = 0.1;
  constexpr std::size_t kMinTriplets = 100;
  if (s.size() < kMinTriplets + 2) return std::nullopt;
  RadianSigns r;
  const auto [x_lo, x_hi] = std::minmax_element(s.theta_x_deg.begin(), s.theta_x_deg.end());
  const auto [y_lo, y_hi] = std::minmax_element(s.theta_y_deg.begin(), s.theta_y_deg.end());
  r.max_abs = std::max({-*x_lo, *x_hi, -*y_lo, *y_hi});
  r.range_x = *x_hi - *x_lo;
  r.range_y = *y_hi - *y_lo;
  if (!(r.max_abs <= kPi) || !(r.range_x <= kMaxRange) || !(r.range_y <= kMaxRange)) {
    return std::nullopt;
  }
  std::vector<double> dt(s.size() - 1);
  for (std::size_t i = 0; i + 1 < s.size(); ++i) dt[i] = s.t_s[i + 1] - s.t_s[i];
  std::vector<double> sorted = dt;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2),
                   sorted.end());
  const double median = sorted[sorted.size() / 2];
  double sx = 0, sy = 0;
  std::size_t n = 0;
  for (std::size_t i = 1; i + 1 < s.size(); ++i) {
    if (!(dt[i - 1] <= 1.5 * median) || !(dt[i] <= 1.5 * median)) continue;
    const double dx = s.theta_x_deg[i + 1] - 2 * s.theta_x_deg[i] + s.theta_x_deg[i - 1];
    const double dy = s.theta_y_deg[i + 1] - 2 * s.theta_y_deg[i] + s.theta_y_deg[i - 1];
    sx += dx * dx;
    sy += dy * dy;
    ++n;
  }
  if (n < kMinTriplets) return std::nullopt;
  const double to_noise_arcsec = 3600.0 / std::sqrt(6.0 * static_cast<double>(n));
  r.noise_x_arcsec = std::sqrt(sx) * to_noise_arcsec;
  r.noise_y_arcsec = std::sqrt(sy) * to_noise_arcsec;
  if (!(std::min(r.noise_x_arcsec, r.noise_y_arcsec) < kNoiseFloorArcsec)) return std::nullopt;
  return r;
}

std::optional<InputWarning> RadiansWarning(const core::Series& s, std::string_view remedy) {
  const std::optional<RadianSigns> r = LooksLikeRadians(s);
  if (!r) return std::nullopt;
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "the angles look like radians, not degrees: every |angle| ≤ π (largest %.3g), "
                "the day-scale range is %.3g / %.3g (inner / outer; a cone of up to 10° in "
                "radians) and the noise read as degrees is %.3g″ / %.3g″, below any servo-table "
                "encoder; ",
                r->max_abs, r->range_x, r->range_y, r->noise_x_arcsec, r->noise_y_arcsec);
  return MakeInputWarning("angle_unit", std::string(buf) + std::string(remedy));
}

namespace {

// Parses a record document (ParseRecordCsv): rows kept with their line
// numbers, in file order; ordering and duplicates are settled in Finish().
class RecordParser {
 public:
  explicit RecordParser(const RecordReadOptions& o) : options_(o) {}

  std::optional<core::Error> Feed(std::string_view text) {
    return ForEachLine(text, line_no_, [this](std::string_view line) { return Line(line); });
  }

  void Reserve(std::size_t rows) {
    t_.reserve(rows);
    x_.reserve(rows);
    y_.reserve(rows);
    lines_.reserve(rows);
  }

  core::Result<RecordRead> Finish() && {
    if (!have_header_) {
      return core::Error{core::ErrorCode::kEmptyInput, "no header and no data: the input is empty"};
    }
    if (t_.empty()) {
      return core::Error{core::ErrorCode::kEmptyInput,
                         "line " + std::to_string(header_line_) + ": header but no data rows"};
    }
    RecordRead out;
    out.rows = t_.size();
    out.delimiter = cols_.delimiter;
    out.angle_unit = options_.angle_unit;
    if (auto err = CheckTimestampUnit()) return *err;

    // Row order by (t to 1 µs, file order): the service's sample key, first
    // occurrence first. A file in order (the common case) is not sorted.
    const auto key_of = [this](std::size_t i) { return std::llround(t_[i] * 1e6); };
    bool sorted = true;    // keys never decrease
    bool distinct = true;  // and never repeat
    for (std::size_t i = 1; i < t_.size(); ++i) {
      if (t_[i] < t_[i - 1]) ++out.out_of_order;
    }
    for (std::size_t i = 1; i < t_.size() && sorted; ++i) {
      const std::int64_t a = key_of(i - 1), b = key_of(i);
      sorted = b >= a;
      distinct = distinct && b != a;
    }
    std::vector<std::size_t> order;
    if (!sorted) {
      std::vector<std::int64_t> key(t_.size());
      for (std::size_t i = 0; i < t_.size(); ++i) key[i] = key_of(i);
      order.resize(t_.size());
      for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
      std::stable_sort(order.begin(), order.end(),
                       [&key](std::size_t a, std::size_t b) { return key[a] < key[b]; });
    }
    double scale = 1;
    if (options_.angle_unit == AngleUnit::kRad) scale = 180.0 / 3.14159265358979323846;
    if (options_.angle_unit == AngleUnit::kArcsec) scale = 1.0 / 3600.0;
    if (sorted && distinct) {
      // The common case: the columns become the series as they are.
      if (scale != 1) {
        for (double& v : x_) v *= scale;
        for (double& v : y_) v *= scale;
      }
      out.series.t_s = std::move(t_);
      out.series.theta_x_deg = std::move(x_);
      out.series.theta_y_deg = std::move(y_);
      return WithUnitWarning(std::move(out));
    }
    out.series.reserve(t_.size());
    std::size_t kept = 0;  // row index of the last sample kept
    std::int64_t kept_key = 0;
    for (std::size_t n = 0; n < t_.size(); ++n) {
      const std::size_t i = sorted ? n : order[n];
      const std::int64_t k = key_of(i);
      if (n > 0 && k == kept_key) {
        if (x_[i] == x_[kept] && y_[i] == y_[kept]) {
          ++out.duplicates;
          continue;
        }
        return core::Error{
            core::ErrorCode::kConflictingDuplicate,
            LineError(lines_[i], "t = " + Shortest(t_[i]) + " with theta_x = " + Shortest(x_[i]) +
                                     ", theta_y = " + Shortest(y_[i]) + " conflicts with line " +
                                     std::to_string(lines_[kept]) + " at the same t (to 1 µs): " +
                                     "theta_x = " + Shortest(x_[kept]) + ", theta_y = " +
                                     Shortest(y_[kept]) + " (remove one of the two rows)")};
      }
      kept = i;
      kept_key = k;
      out.series.push_back(t_[i], x_[i] * scale, y_[i] * scale);
    }
    return WithUnitWarning(std::move(out));
  }

 private:
  // `out` with the angle_unit warning added when a record read as degrees
  // looks like radians (LooksLikeRadians).
  RecordRead WithUnitWarning(RecordRead out) const {
    if (options_.angle_unit == AngleUnit::kDeg) {
      if (auto w = RadiansWarning(out.series, "if the file is in radians, pass --angle-unit rad")) {
        out.warnings.push_back(std::move(*w));
      }
    }
    return out;
  }

  // t of at least 1e11 s (year 5138) is not Unix seconds: milliseconds,
  // microseconds or nanoseconds by its magnitude (2026 is 1.77e9 s).
  std::optional<core::Error> CheckTimestampUnit() const {
    std::size_t i = 0;
    for (std::size_t k = 1; k < t_.size(); ++k) {
      if (std::fabs(t_[k]) > std::fabs(t_[i])) i = k;
    }
    const double a = std::fabs(t_[i]);
    if (a < 1e11) return std::nullopt;
    const char* unit = a < 1e14 ? "milliseconds" : a < 1e17 ? "microseconds" : "nanoseconds";
    const char* factor = a < 1e14 ? "1000" : a < 1e17 ? "1e6" : "1e9";
    return core::Error{
        core::ErrorCode::kTimestampUnit,
        LineError(lines_[i], "t = " + Shortest(t_[i]) + " is too large for Unix seconds: it " +
                                 "looks like " + unit + " since the epoch; write t in seconds " +
                                 "(divide by " + factor + ") or as ISO-8601 " +
                                 "(2026-03-01T12:00:00.125Z)")};
  }

  std::optional<core::Error> Line(std::string_view line) {
    if (!have_header_) {
      auto header = ParseCsvHeader(line, options_.columns, options_.delimiter);
      if (!header)
        return core::Error{header.error().code, LineError(line_no_, header.error().message)};
      cols_ = *header;
      cols_.iso_time = true;
      have_header_ = true;
      header_line_ = line_no_;
      return std::nullopt;
    }
    if (auto err = ParseCsvSample(line, cols_, sample_)) {
      return core::Error{core::ErrorCode::kBadRow, LineError(line_no_, *err)};
    }
    t_.push_back(sample_.t_s);
    x_.push_back(sample_.theta_x_deg);
    y_.push_back(sample_.theta_y_deg);
    lines_.push_back(line_no_);
    return std::nullopt;
  }

  RecordReadOptions options_;
  bool have_header_ = false;
  CsvColumns cols_;
  std::size_t line_no_ = 0;
  std::size_t header_line_ = 0;
  Sample sample_;
  std::vector<double> t_, x_, y_;  // as read (angles in the file's unit)
  std::vector<std::size_t> lines_;
};

}  // namespace

core::Result<RecordRead> ParseRecordCsv(std::string_view text, const RecordReadOptions& options) {
  RecordParser parser(options);
  parser.Reserve(static_cast<std::size_t>(std::count(text.begin(), text.end(), '\n')) + 1);
  if (auto err = parser.Feed(text)) return *err;
  return std::move(parser).Finish();
}

core::Result<RecordRead> ReadRecordCsv(const std::string& path, const RecordReadOptions& options) {
  return ParseInput<RecordRead>(
      path, [&options](std::string_view text) { return ParseRecordCsv(text, options); },
      [&options](std::FILE* f, const std::string& name) -> core::Result<RecordRead> {
        // Pipes: the whole text (rows may come in any order, so all are kept).
        std::string text;
        char buf[1 << 16];
        std::size_t n;
        while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) text.append(buf, n);
        if (std::ferror(f)) {
          return core::Error{core::ErrorCode::kIo,
                             "cannot read '" + name + "': " + std::strerror(errno)};
        }
        return ParseRecordCsv(text, options);
      });
}

namespace {

constexpr std::string_view kHeader = "t,theta_x,theta_y\n";
// A row of finite values in fixed notation needs at most 3 × 330 bytes.
constexpr std::size_t kMaxRow = 3 * 340;

// Writes row i at p; [p, p + kMaxRow) must be writable.
char* WriteRow(char* p, const core::Series& s, std::size_t i) {
  char* const end = p + kMaxRow;
  p = WriteFixed(p, end, s.t_s[i], 6);
  *p++ = ',';
  p = WriteFixed(p, end, s.theta_x_deg[i], 9);
  *p++ = ',';
  p = WriteFixed(p, end, s.theta_y_deg[i], 9);
  *p++ = '\n';
  return p;
}

}  // namespace

std::string FormatSamplesCsv(const core::Series& s) {
  std::string out;
  // A typical row is about 43 bytes ("1767225600.100000,-0.410900000,1.928800000").
  out.resize(kHeader.size() + s.size() * 44 + kMaxRow);
  char* p = std::copy(kHeader.begin(), kHeader.end(), out.data());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (static_cast<std::size_t>(out.data() + out.size() - p) < kMaxRow) {
      const std::size_t used = static_cast<std::size_t>(p - out.data());
      out.resize(out.size() * 2 + kMaxRow);
      p = out.data() + used;
    }
    p = WriteRow(p, s, i);
  }
  out.resize(static_cast<std::size_t>(p - out.data()));
  return out;
}

std::optional<std::string> WriteSamplesCsv(const core::Series& s, std::FILE* f) {
  constexpr std::size_t kBlock = std::size_t{1} << 20;
  std::unique_ptr<char[]> buf = std::make_unique_for_overwrite<char[]>(kBlock + kMaxRow);
  char* p = std::copy(kHeader.begin(), kHeader.end(), buf.get());
  for (std::size_t i = 0;; ++i) {
    const bool last = i == s.size();
    if (last || static_cast<std::size_t>(p - buf.get()) >= kBlock) {
      const auto n = static_cast<std::size_t>(p - buf.get());
      if (std::fwrite(buf.get(), 1, n, f) != n) return std::string(std::strerror(errno));
      p = buf.get();
    }
    if (last) break;
    p = WriteRow(p, s, i);
  }
  if (std::fflush(f) != 0) return std::string(std::strerror(errno));
  return std::nullopt;
}

}  // namespace servodrift::server
