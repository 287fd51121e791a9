// Test support: a table frame format (client/frame.h FrameFormatText) from
// one compact string, so a table of cases fits on a line.
#pragma once

#include <gtest/gtest.h>

#include <string>

#include "client/frame.h"

namespace servodrift::test_support {

// FrameFormatText from "key=value|key=value" (keys: its member names); an
// unknown key fails the calling test.
inline server::FrameFormatText Fmt(const std::string& spec) {
  server::FrameFormatText t;
  std::size_t start = 0;
  while (start < spec.size()) {
    std::size_t end = spec.find('|', start);
    if (end == std::string::npos) end = spec.size();
    const std::string kv = spec.substr(start, end - start);
    const std::size_t eq = kv.find('=');
    const std::string k = kv.substr(0, eq), v = kv.substr(eq + 1);
    if (k == "columns")
      t.columns = v;
    else if (k == "delim")
      t.delim = v;
    else if (k == "angle_unit")
      t.angle_unit = v;
    else if (k == "time_unit")
      t.time_unit = v;
    else if (k == "time_source")
      t.time_source = v;
    else if (k == "checksum")
      t.checksum = v;
    else if (k == "tag")
      t.tag = v;
    else if (k == "max_line_bytes")
      t.max_line_bytes = std::stoul(v);
    else
      ADD_FAILURE() << "Fmt: unknown key " << k;
    start = end + 1;
  }
  return t;
}

}  // namespace servodrift::test_support
