// A fresh directory for a test or benchmark, removed with its files.
#pragma once

#include <stdlib.h>  // mkdtemp

#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <system_error>

namespace servodrift::test_support {

class TempDir {
 public:
  // Creates <base>/<prefix>XXXXXX; base is $base_env if that variable is set
  // (e.g. to benchmark on a particular disk), else the system temp dir.
  explicit TempDir(const std::string& prefix, const char* base_env = nullptr) {
    const char* env = base_env != nullptr ? std::getenv(base_env) : nullptr;
    const std::filesystem::path base =
        env != nullptr ? std::filesystem::path(env) : std::filesystem::temp_directory_path();
    std::string tmpl = (base / (prefix + "XXXXXX")).string();
    if (mkdtemp(tmpl.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace servodrift::test_support
