// Inspecting generated HTML pages in tests (the acceptance reports).
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "support/temp_dir.h"

namespace servodrift::test_support {

// Python's XML parser (well-formedness) and HTML parser over an HTML page,
// and what they found, as JSON: {"root", "scripts", "styles", "external"
// (src/href attributes), "svg" (in all), "campaigns": [{"svg", "polylines", "min_points",
// "h2"} per <section class="campaign">], "html_tags"}; null (and a test
// failure) when the page does not parse. Needs /usr/bin/python3.
inline nlohmann::json InspectHtml(const TempDir& dir, const std::string& html) {
  const std::string html_path = dir.file("page.html");
  std::ofstream(html_path, std::ios::binary) << html;
  const std::string script = dir.file("check.py");
  std::ofstream(script) << R"py(
import json, sys, xml.etree.ElementTree as ET
from html.parser import HTMLParser
src = open(sys.argv[1], encoding="utf-8").read()
root = ET.fromstring(src)  # raises on anything not well-formed
def local(tag):
    return tag.rsplit("}", 1)[-1]
out = {"root": local(root.tag), "campaigns": [], "scripts": 0, "external": 0, "styles": 0, "svg": 0}
for el in root.iter():
    t = local(el.tag)
    if t == "script":
        out["scripts"] += 1
    if t == "svg":
        out["svg"] += 1
    if t == "style":
        out["styles"] += 1
    for k in el.attrib:
        if local(k) in ("src", "href"):
            out["external"] += 1
    if t == "section" and "campaign" in el.get("class", "").split():
        svgs = [e for e in el.iter() if local(e.tag) == "svg"]
        polys = [e for e in el.iter() if local(e.tag) == "polyline"]
        npts = [len(p.get("points", "").split()) for p in polys]
        h2 = next(e for e in el.iter() if local(e.tag) == "h2")
        out["campaigns"].append({"svg": len(svgs), "polylines": len(polys),
                                 "min_points": min(npts) if npts else 0,
                                 "h2": "".join(h2.itertext())})
class P(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = {}
    def handle_starttag(self, tag, attrs):
        self.tags[tag] = self.tags.get(tag, 0) + 1
    handle_startendtag = handle_starttag
p = P()
p.feed(src)
out["html_tags"] = p.tags
print(json.dumps(out))
)py";
  const std::string out = dir.file("out.json");
  const std::string cmd = "/usr/bin/python3 " + script + " " + html_path + " > " + out;
  const int rc = std::system(cmd.c_str());
  if (rc != 0) {
    ADD_FAILURE() << "python failed (" << rc << "): the HTML does not parse";
    return nullptr;
  }
  std::ifstream in(out);
  return nlohmann::json::parse(in);
}

}  // namespace servodrift::test_support
