// The dashboard's static files (see net/static_files.h).
#include "net/static_files.h"

#include <openssl/evp.h>

#include <algorithm>
#include <array>
#include <fstream>
#include <sstream>
#include <string_view>
#include <system_error>
#include <utility>

namespace servodrift::server {
namespace {

namespace fs = std::filesystem;

std::string StrongEtag(std::string_view bytes) {
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(bytes.data(), bytes.size(), md, &len, EVP_sha256(), nullptr);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out = "\"";
  for (unsigned int i = 0; i < std::min(len, 16u); ++i) {  // 128 bits is plenty
    out += kHex[md[i] >> 4];
    out += kHex[md[i] & 15];
  }
  return out + "\"";
}

// True when an If-None-Match value ("a", "b" / W/"a" / *) names `etag`.
bool EtagMatches(std::string_view header, std::string_view etag) {
  while (!header.empty()) {
    const std::size_t comma = header.find(',');
    std::string_view tag = header.substr(0, comma);
    while (!tag.empty() && (tag.front() == ' ' || tag.front() == '\t')) tag.remove_prefix(1);
    while (!tag.empty() && (tag.back() == ' ' || tag.back() == '\t')) tag.remove_suffix(1);
    if (tag == "*") return true;
    if (tag.substr(0, 2) == "W/") tag.remove_prefix(2);  // weak comparison (RFC 9110 §13.1.2)
    if (tag == etag) return true;
    if (comma == std::string_view::npos) break;
    header.remove_prefix(comma + 1);
  }
  return false;
}

constexpr char kHtmlPolicy[] =
    "default-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data:; "
    "connect-src 'self'; frame-src 'self'; frame-ancestors 'self'; base-uri 'none'; "
    "form-action 'none'";

}  // namespace

std::string StaticFiles::ContentType(const std::string& name) {
  static const std::array<std::pair<std::string_view, std::string_view>, 14> kTypes{{
      {".html", "text/html; charset=utf-8"},
      {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},
      {".json", "application/json"},
      {".map", "application/json"},
      {".svg", "image/svg+xml"},
      {".png", "image/png"},
      {".ico", "image/x-icon"},
      {".txt", "text/plain; charset=utf-8"},
      {".woff2", "font/woff2"},
      {".webmanifest", "application/manifest+json"},
      {".jpg", "image/jpeg"},
      {".gif", "image/gif"},
  }};
  const std::string ext = fs::path(name).extension().string();
  for (const auto& [e, type] : kTypes) {
    if (ext == e) return std::string(type);
  }
  return "application/octet-stream";
}

core::Result<StaticFiles> StaticFiles::Load(const fs::path& root, std::size_t max_total_bytes) {
  const auto fail = [&](const std::string& why) {
    return core::Error{core::ErrorCode::kWebRoot, "web_root " + root.string() + ": " + why};
  };
  std::error_code ec;
  if (!fs::is_directory(root, ec)) return fail("not a directory");
  if (!fs::is_regular_file(root / "index.html", ec)) {
    return fail("no index.html (build the dashboard: cd web && npm ci && npm run build)");
  }
  StaticFiles out;
  out.root_ = root;
  fs::recursive_directory_iterator it(root, fs::directory_options::none, ec);
  if (ec) return fail(ec.message());
  for (; it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) return fail(ec.message());
    const fs::directory_entry& entry = *it;
    // symlink_status: a link is skipped, never followed out of the root.
    if (!fs::is_regular_file(entry.symlink_status(ec))) continue;
    const std::string rel = fs::relative(entry.path(), root, ec).generic_string();
    if (ec || rel.empty() || rel.rfind("..", 0) == 0) continue;
    std::ifstream in(entry.path(), std::ios::binary);
    std::ostringstream body;
    body << in.rdbuf();
    if (!in && !in.eof()) return fail("cannot read " + rel);
    File f;
    f.body = std::move(body).str();
    out.total_bytes_ += f.body.size();
    if (out.total_bytes_ > max_total_bytes) {
      return fail("more than " + std::to_string(max_total_bytes) + " bytes of files");
    }
    f.content_type = ContentType(rel);
    f.etag = StrongEtag(f.body);
    f.html = f.content_type.rfind("text/html", 0) == 0;
    out.files_.emplace(rel, std::move(f));
  }
  if (ec) return fail(ec.message());
  return out;
}

std::optional<Response> StaticFiles::Serve(const Request& req) const {
  std::string rel = req.path;
  if (rel.empty() || rel.front() != '/') return std::nullopt;
  rel.erase(0, 1);
  if (rel.empty() || rel.back() == '/') rel += "index.html";
  auto it = files_.find(rel);  // only names found at load time: no traversal possible
  if (it == files_.end()) return std::nullopt;
  const File& f = it->second;
  Response r;
  r.content_type = f.content_type;
  r.headers.emplace_back("ETag", f.etag);
  // File names carry no content hash, so every file is revalidated (a 304
  // costs one round trip): a new release is never mixed with stale modules.
  r.headers.emplace_back("Cache-Control", "no-cache");
  r.headers.emplace_back("X-Content-Type-Options", "nosniff");
  if (f.html) {
    r.headers.emplace_back("Content-Security-Policy", kHtmlPolicy);
    r.headers.emplace_back("Referrer-Policy", "no-referrer");
  }
  if (EtagMatches(req.Header("if-none-match"), f.etag)) {
    r.status = 304;
    return r;
  }
  r.body = f.body;
  return r;
}

}  // namespace servodrift::server
