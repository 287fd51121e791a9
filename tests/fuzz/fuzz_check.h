// Helpers shared by the libFuzzer targets: an invariant check that aborts
// (libFuzzer then saves the input as a crash), and the line splitting of the
// wire formats (LF or CRLF, numbered from 1).
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdio>
#include <cstdlib>
#include <string_view>

#include "wire/csv.h"

// Aborts with the failed condition; a macro for __FILE__/__LINE__/#cond.
#define FUZZ_CHECK(cond)                                                                  \
  do {                                                                                    \
    if (!(cond)) {                                                                        \
      std::fprintf(stderr, "%s:%d: invariant violated: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                       \
    }                                                                                     \
  } while (0)

namespace servodrift::fuzz {

inline bool Finite(const server::Sample& s) {
  return std::isfinite(s.t_s) && std::isfinite(s.theta_x_deg) && std::isfinite(s.theta_y_deg);
}

// Calls fn(line_no, line) for every line of `text` split at '\n' (the line
// keeps a CR before the LF), line_no from 1. A final line without '\n' counts;
// an empty text has no lines.
template <typename F>
void ForEachRawLine(std::string_view text, F&& fn) {
  std::size_t line_no = 0;
  while (!text.empty()) {
    const std::size_t nl = text.find('\n');
    fn(++line_no, text.substr(0, nl));
    text = nl == std::string_view::npos ? std::string_view() : text.substr(nl + 1);
  }
}

// The parsers' notion of a blank line: only spaces, tabs, CR, VT and FF
// (the whitespace csv.cc trims).
inline bool BlankLine(std::string_view line) {
  return line.find_first_not_of(" \t\r\v\f") == std::string_view::npos;
}

}  // namespace servodrift::fuzz
