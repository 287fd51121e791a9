// The ingest wire formats (see wire/ingest_protocol.h).
#include "wire/ingest_protocol.h"

#include <cmath>
#include <nlohmann/json.hpp>
#include <utility>

#include "wire/csv.h"
#include "wire/json_util.h"

namespace servodrift::server {
namespace {

using nlohmann::json;

// The three columns of a TCP data line, in order.
constexpr CsvColumns kLineColumns{0, 1, 2, 3};

// The whitespace csv.cc trims from fields, so a line the file parser
// (ParseSamplesCsv) skips as blank is skipped here too.
constexpr std::string_view kSpace = " \t\r\v\f";

bool IsBlank(std::string_view line) {
  return line.find_first_not_of(kSpace) == std::string_view::npos;
}

core::Error BadHello(std::string message) {
  return {core::ErrorCode::kBadHello, std::move(message)};
}

// A JSON value that must be a string, or the reason it is not.
std::optional<std::string> StringField(const json& j, const char* key, std::string& out) {
  auto it = j.find(key);
  if (it == j.end()) return std::string("missing '") + key + "'";
  if (!it->is_string() || it->get_ref<const std::string&>().empty()) {
    return std::string("'") + key + "' must be a non-empty string";
  }
  out = it->get<std::string>();
  return std::nullopt;
}

// Splits `body` into lines (LF or CRLF), calling fn(line_no, line) for each
// non-blank line until fn returns false.
template <typename F>
void ForEachLine(std::string_view body, F&& fn) {
  std::size_t line_no = 0;
  while (!body.empty()) {
    const std::size_t nl = body.find('\n');
    std::string_view line = body.substr(0, nl);
    body = nl == std::string_view::npos ? std::string_view() : body.substr(nl + 1);
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (IsBlank(line)) continue;
    if (!fn(line_no, line)) return;
  }
}

}  // namespace

core::Result<Hello> ParseHello(std::string_view line) {
  if (line.size() > kMaxHelloBytes) return BadHello("hello longer than 4096 bytes");
  const json j = json::parse(line, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return BadHello("hello must be a JSON object");
  Hello h;
  if (auto err = StringField(j, "token", h.token)) return BadHello(*err);
  const auto run = j.find("run");
  if (run != j.end()) {
    if (j.contains("table") || j.contains("gyro")) {
      return BadHello("give either 'run' or 'table' and 'gyro', not both");
    }
    if (!run->is_number_integer() || run->get<std::int64_t>() <= 0) {
      return BadHello("'run' must be a positive integer");
    }
    h.run = run->get<std::int64_t>();
  } else {
    if (auto err = StringField(j, "table", h.table)) return BadHello(*err + " (or 'run')");
    if (auto err = StringField(j, "gyro", h.gyro)) return BadHello(*err);
  }
  if (auto g = j.find("gaps"); g != j.end()) {
    if (!g->is_boolean()) return BadHello("'gaps' must be a boolean");
    h.gaps = g->get<bool>();
  }
  if (auto g = j.find("new_gyro"); g != j.end()) {
    if (g->is_boolean()) {
      h.new_gyro = g->get<bool>();
    } else if (g->is_number_integer() && (*g == 0 || *g == 1)) {
      h.new_gyro = *g == 1;
    } else {
      return BadHello("'new_gyro' must be true, false, 1 or 0");
    }
    if (h.run && h.new_gyro) return BadHello("'new_gyro' goes with 'table' and 'gyro', not 'run'");
  }
  return h;
}

std::string FormatHello(const Hello& hello) {
  json j;
  if (hello.run) {
    j["run"] = *hello.run;
  } else {
    j["table"] = hello.table;
    j["gyro"] = hello.gyro;
  }
  j["token"] = hello.token;
  if (hello.gaps) j["gaps"] = true;
  if (hello.new_gyro) j["new_gyro"] = true;
  // Replace, not throw, on invalid UTF-8 (e.g. a token from a command line).
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

ParsedLine ParseSampleLine(std::string_view line, Sample& out) {
  if (IsBlank(line)) return {LineKind::kSkip, {}};
  if (line.size() > kMaxSampleLineBytes) return {LineKind::kError, "line longer than 1024 bytes"};
  const std::size_t first = line.find_first_not_of(kSpace);
  if (line[first] == 't' || line[first] == 'T' || line[first] == '"') {
    auto header = ParseCsvHeader(line);
    if (header && header->t == 0 && header->theta_x == 1 && header->theta_y == 2 &&
        header->count == 3) {
      return {LineKind::kSkip, {}};
    }
  }
  if (auto err = ParseCsvSample(line, kLineColumns, out)) return {LineKind::kError, *err};
  return {LineKind::kSample, {}};
}

std::string FormatHelloOk(std::int64_t run, std::optional<double> last_t, const HelloGaps* gaps) {
  json j{{"ok", true}, {"run", run}, {"last_t", Num(last_t)}};
  if (gaps != nullptr) {
    j["first_t"] = Num(gaps->first_t);
    json list = json::array();
    for (auto [a, b] : gaps->gaps) list.push_back(json::array({Num(a), Num(b)}));
    j["gaps"] = std::move(list);
    j["gaps_complete"] = gaps->complete;
    if (!gaps->complete && gaps->through_t) j["gaps_through"] = Num(gaps->through_t);
  }
  return j.dump();
}

std::string FormatHelloRefused(std::string_view error, std::optional<std::int64_t> retry_ms) {
  json j{{"ok", false}, {"error", std::string(error)}};
  if (retry_ms) j["retry_ms"] = *retry_ms;
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::string FormatBusy(std::string_view reason, std::int64_t retry_ms) {
  return json{{"busy", std::string(reason)}, {"retry_ms", retry_ms}}.dump(
      -1, ' ', false, json::error_handler_t::replace);
}

std::string FormatLineError(std::string_view error, std::int64_t line) {
  return json{{"error", std::string(error)}, {"line", line}}.dump(-1, ' ', false,
                                                                  json::error_handler_t::replace);
}

std::string FormatAck(std::optional<double> newest_t, std::int64_t count, std::int64_t lines) {
  return json{{"ack", Num(newest_t)}, {"count", count}, {"lines", lines}}.dump();
}

core::Result<ServerMessage> ParseServerMessage(std::string_view line) {
  const auto bad = [&](const char* why) {
    return core::Error{core::ErrorCode::kBadMessage,
                       std::string(why) + ": " + std::string(line.substr(0, 200))};
  };
  const json j = json::parse(line, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return bad("not a JSON object");
  const auto number_or_null = [](const json& v) -> std::optional<std::optional<double>> {
    if (v.is_null()) return std::optional<double>();
    if (v.is_number()) return std::optional<double>(v.get<double>());
    return std::nullopt;
  };
  const auto integer = [&](const char* key) -> std::optional<std::int64_t> {
    auto it = j.find(key);
    if (it == j.end() || !it->is_number_integer()) return std::nullopt;
    return it->get<std::int64_t>();
  };
  ServerMessage m;
  if (auto ok = j.find("ok"); ok != j.end()) {
    if (!ok->is_boolean()) return bad("'ok' must be a boolean");
    if (ok->get<bool>()) {
      m.kind = ServerMessage::Kind::kHelloOk;
      auto run = integer("run");
      auto last = j.contains("last_t") ? number_or_null(j["last_t"]) : std::nullopt;
      if (!run || !last) return bad("hello answer without run/last_t");
      m.run = *run;
      m.t = *last;
      if (auto g = j.find("gaps"); g != j.end()) {
        HelloGaps hg;
        if (!g->is_array()) return bad("'gaps' must be an array");
        for (const json& pair : *g) {
          if (!pair.is_array() || pair.size() != 2 || !pair[0].is_number() ||
              !pair[1].is_number() || !std::isfinite(pair[0].get<double>()) ||
              !std::isfinite(pair[1].get<double>()) ||
              pair[0].get<double>() >= pair[1].get<double>()) {
            return bad("'gaps' must hold [from, to] pairs of increasing numbers");
          }
          hg.gaps.emplace_back(pair[0].get<double>(), pair[1].get<double>());
        }
        auto first = j.contains("first_t") ? number_or_null(j["first_t"]) : std::nullopt;
        const auto complete = j.find("gaps_complete");
        if (!first || complete == j.end() || !complete->is_boolean()) {
          return bad("'gaps' without first_t/gaps_complete");
        }
        hg.first_t = *first;
        hg.complete = complete->get<bool>();
        if (auto c = j.find("gaps_through");
            c != j.end() && c->is_number() && std::isfinite(c->get<double>())) {
          hg.through_t = c->get<double>();
        }
        m.hello_gaps = std::move(hg);
      }
      return m;
    }
    m.kind = ServerMessage::Kind::kHelloRefused;
    if (auto e = j.find("error"); e != j.end() && e->is_string()) m.error = e->get<std::string>();
    if (auto r = integer("retry_ms"); r && *r >= 0) m.retry_ms = *r;
    return m;
  }
  if (auto busy = j.find("busy"); busy != j.end()) {
    auto r = integer("retry_ms");
    if (!busy->is_string() || !r || *r < 0) return bad("busy without reason/retry_ms");
    m.kind = ServerMessage::Kind::kBusy;
    m.error = busy->get<std::string>();
    m.retry_ms = *r;
    return m;
  }
  if (auto ack = j.find("ack"); ack != j.end()) {
    m.kind = ServerMessage::Kind::kAck;
    auto t = number_or_null(*ack);
    auto count = integer("count");
    if (!t || !count) return bad("ack without t/count");
    m.t = *t;
    m.count = *count;
    m.lines = integer("lines").value_or(0);
    return m;
  }
  if (auto e = j.find("error"); e != j.end() && e->is_string()) {
    auto line_no = integer("line");
    if (!line_no) return bad("error without line");
    m.kind = ServerMessage::Kind::kLineError;
    m.error = e->get<std::string>();
    m.line = *line_no;
    return m;
  }
  return bad("unknown message");
}

ParsedBody ParseCsvBody(std::string_view body) {
  ParsedBody out;
  std::optional<CsvColumns> cols;
  ForEachLine(body, [&](std::size_t line_no, std::string_view line) {
    if (!cols) {
      auto h = ParseCsvHeader(line);
      if (!h) {
        out.rejects.push_back({line_no, h.error().message});
        return false;  // nothing parses without a header
      }
      cols = *h;
      return true;
    }
    Sample s;
    if (auto err = ParseCsvSample(line, *cols, s)) {
      out.rejects.push_back({line_no, *err});
    } else {
      out.samples.push_back(s);
      out.lines.push_back(line_no);
    }
    return true;
  });
  return out;
}

ParsedBody ParseNdjsonBody(std::string_view body) {
  ParsedBody out;
  ForEachLine(body, [&](std::size_t line_no, std::string_view line) {
    const json j = json::parse(line, nullptr, false);
    if (j.is_discarded()) {
      out.rejects.push_back({line_no, "invalid JSON"});
      return true;
    }
    if (!j.is_object()) {
      out.rejects.push_back({line_no, "expected a JSON object"});
      return true;
    }
    Sample s;
    const char* missing = nullptr;
    for (auto [key, dst] : {std::pair<const char*, double*>{"t", &s.t_s},
                            {"theta_x", &s.theta_x_deg},
                            {"theta_y", &s.theta_y_deg}}) {
      auto it = j.find(key);
      if (it == j.end() || !it->is_number()) {
        missing = key;
        break;
      }
      *dst = it->get<double>();
    }
    if (missing != nullptr) {
      out.rejects.push_back({line_no, std::string("missing or non-numeric '") + missing + "'"});
      return true;
    }
    out.samples.push_back(s);
    out.lines.push_back(line_no);
    return true;
  });
  return out;
}

}  // namespace servodrift::server
