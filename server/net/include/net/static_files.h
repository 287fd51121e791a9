// The dashboard's static files, served by `servodrift serve` at
// "/" beside the API.
//
// The directory (web_root, normally web/dist after `npm run build`) is read
// once, at start-up, into memory. A request can only name a file that was
// found there, so no request ever reaches the file system: no path
// traversal, no symlink escape, no file appearing later. Symbolic links and
// anything but regular files are skipped. Restart to serve new files.
//
// Caching: every file has a strong ETag (SHA-256 of its bytes) and
// `If-None-Match` is answered 304. Every file is `Cache-Control: no-cache`
// (kept, but revalidated on each use: the names carry no content hash, so a
// longer max-age could mix a new index.html with stale modules after an
// upgrade). HTML pages also carry a Content-Security-Policy that allows
// nothing from another origin.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <unordered_map>

#include "core/result.h"
#include "net/router.h"

namespace servodrift::server {

class StaticFiles {
 public:
  // Reads every regular file under `root`. Errors "web_root" (naming the
  // directory): not a directory, no index.html at its top, unreadable, or
  // more than `max_total_bytes` in all.
  static core::Result<StaticFiles> Load(const std::filesystem::path& root,
                                        std::size_t max_total_bytes = 64u << 20);

  // The answer to GET `req.path` ("/" and "…/" mean "…/index.html"): 200 with
  // the file, or 304 when the request's If-None-Match names its ETag;
  // nullopt when there is no such file.
  std::optional<Response> Serve(const Request& req) const;

  std::size_t file_count() const { return files_.size(); }
  std::size_t total_bytes() const { return total_bytes_; }
  const std::filesystem::path& root() const { return root_; }

  // The media type served for a file name ("app.js" → "text/javascript;
  // charset=utf-8"); application/octet-stream when unknown.
  static std::string ContentType(const std::string& name);

 private:
  struct File {
    std::string body;
    std::string content_type;
    std::string etag;  // quoted
    bool html = false;
  };
  std::filesystem::path root_;
  std::unordered_map<std::string, File> files_;  // by path relative to root, '/'-separated
  std::size_t total_bytes_ = 0;
};

}  // namespace servodrift::server
