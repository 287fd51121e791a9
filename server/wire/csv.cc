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
  // A UTF-8 byte-order mark, as some editors write, is not part of the name.
  if (line.substr(0, 3) == "\xEF\xBB\xBF") line.remove_prefix(3);
  CsvColumns cols;
  int index = 0;
  std::string duplicate;
  std::size_t pos = 0;
  while (true) {
    const std::size_t comma = line.find(',', pos);
    const std::string_view name = Unquote(
        Trim(line.substr(pos, comma == std::string_view::npos ? line.size() - pos : comma - pos)));
    int* slot = nullptr;
    if (name == kColT) slot = &cols.t;
    if (name == kColX) slot = &cols.theta_x;
    if (name == kColY) slot = &cols.theta_y;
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
    return core::Error{"bad_header", "duplicate column '" + duplicate + "' in header"};
  }
  std::string missing;
  for (auto [col, name] :
       {std::pair{cols.t, kColT}, std::pair{cols.theta_x, kColX}, std::pair{cols.theta_y, kColY}}) {
    if (col >= 0) continue;
    if (!missing.empty()) missing += ", ";
    missing += name;
  }
  if (!missing.empty()) {
    return core::Error{"bad_header", "missing column " + missing +
                                         " (a header line naming t,theta_x,theta_y is required; "
                                         "got " +
                                         Quote(Trim(line)) + ")"};
  }
  return cols;
}

std::optional<std::string> ParseCsvSample(std::string_view line, const CsvColumns& cols,
                                          Sample& out) {
  int index = 0;
  int found = 0;
  std::size_t pos = 0;
  while (true) {
    const void* hit = std::memchr(line.data() + pos, ',', line.size() - pos);
    const std::size_t end =
        hit == nullptr ? line.size()
                       : static_cast<std::size_t>(static_cast<const char*>(hit) - line.data());
    if (index == cols.t || index == cols.theta_x || index == cols.theta_y) {
      double* dst = index == cols.t         ? &out.t_s
                    : index == cols.theta_x ? &out.theta_x_deg
                                            : &out.theta_y_deg;
      if (auto err =
              ParseNumber(Trim(line.substr(pos, end - pos)), ColumnName(cols, index), *dst)) {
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

// Incremental document parser: Feed() takes text made of whole lines (the
// final line of the input may lack its '\n'), so a stream can be parsed in
// blocks without holding the whole document.
class DocumentParser {
 public:
  // Returns the first error, or nullopt; after an error the parser is done.
  std::optional<core::Error> Feed(std::string_view text) {
    const char* const data = text.data();
    const std::size_t size = text.size();
    std::size_t pos = 0;
    while (pos < size) {
      const void* hit = std::memchr(data + pos, '\n', size - pos);
      const std::size_t end =
          hit == nullptr ? size : static_cast<std::size_t>(static_cast<const char*>(hit) - data);
      const std::string_view line(data + pos, end - pos);
      pos = end + 1;
      ++line_no_;
      if (line.empty() || IsBlank(line)) continue;
      if (auto err = Line(line)) return err;
    }
    return std::nullopt;
  }

  void Reserve(std::size_t rows) { series_.reserve(rows); }

  core::Result<core::Series> Finish() && {
    if (!have_header_) {
      return core::Error{"empty_input", "no header and no data: the input is empty"};
    }
    if (series_.empty()) {
      return core::Error{"empty_input",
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
      return core::Error{"bad_row", LineError(line_no_, *err)};
    }
    if (!series_.empty() && !(sample_.t_s > prev_t_)) {
      return core::Error{"unsorted",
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
  const bool is_stdin = path == "-";
  std::FILE* f = is_stdin ? stdin : std::fopen(path.c_str(), "rb");
  if (f == nullptr) {
    return core::Error{"io", "cannot open '" + path + "': " + std::strerror(errno)};
  }
  struct Closer {
    std::FILE* f;
    bool owned;
    ~Closer() {
      if (owned) std::fclose(f);
    }
  } closer{f, !is_stdin};
  if (is_stdin) std::clearerr(f);  // stdin may have been read to EOF before

  // A regular file is mapped (pre-faulted: one system call instead of a page
  // fault per 4 KiB, and no copy).
  struct stat st {};
  if (::fstat(fileno(f), &st) == 0 && S_ISREG(st.st_mode) && st.st_size > 0) {
    const auto size = static_cast<std::size_t>(st.st_size);
    void* map = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fileno(f), 0);
    if (map != MAP_FAILED) {
      ::madvise(map, size, MADV_SEQUENTIAL);
      auto parsed = ParseSamplesCsv(std::string_view(static_cast<const char*>(map), size));
      ::munmap(map, size);
      return parsed;
    }
  }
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
    return core::Error{"io", "cannot read '" + path + "': " + std::strerror(errno)};
  }
  if (auto err = parser.Feed(std::string_view(buf.get(), used))) return *err;
  return std::move(parser).Finish();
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
