// Child processes for tests that run the real binary: spawn with arguments
// and extra environment, stdout/stderr to files, signal, wait with a
// deadline, and wait for a line to appear in the output.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

extern char** environ;

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "support/wait_for.h"

namespace servodrift::test_support {

inline std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// What RunShell captured.
struct ShellOutput {
  int exit_code = -1;  // -1: not run, or killed by a signal
  std::string out;     // stdout
  std::string err;     // stderr
};

// Runs `command` through /bin/sh, capturing stdout through a pipe and stderr
// through `err_file` (overwritten).
inline ShellOutput RunShell(const std::string& command, const std::string& err_file) {
  ShellOutput o;
  std::FILE* p = popen((command + " 2>'" + err_file + "'").c_str(), "r");
  if (p == nullptr) return o;
  char buf[65536];
  std::size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) o.out.append(buf, n);
  const int status = pclose(p);
  o.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  o.err = ReadWholeFile(err_file);
  return o;
}

class Process {
 public:
  // Starts `argv[0]` with `argv` and the environment plus `env` ("K=V"),
  // stdin from /dev/null, stdout to `out_file`, stderr to `err_file`
  // (appended, so a restarted server keeps one log).
  Process(const std::vector<std::string>& argv, const std::string& out_file,
          const std::string& err_file, const std::vector<std::string>& env = {})
      : out_(out_file), err_(err_file) {
    // Everything the child needs is built before fork(): after it, only
    // async-signal-safe calls (open, dup2, execve, _exit).
    std::vector<std::string> env_strings;
    for (char** e = environ; *e != nullptr; ++e) env_strings.emplace_back(*e);
    env_strings.insert(env_strings.end(), env.begin(), env.end());
    std::vector<char*> envp, args;
    for (std::string& kv : env_strings) envp.push_back(kv.data());
    envp.push_back(nullptr);
    std::vector<std::string> argv_copy = argv;
    for (std::string& a : argv_copy) args.push_back(a.data());
    args.push_back(nullptr);
    pid_ = ::fork();
    if (pid_ == 0) {
      const int in = ::open("/dev/null", O_RDONLY);
      const int o = ::open(out_file.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      const int e = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (in < 0 || o < 0 || e < 0) ::_exit(127);
      ::dup2(in, 0);
      ::dup2(o, 1);
      ::dup2(e, 2);
      ::execve(args[0], args.data(), envp.data());
      ::_exit(127);
    }
  }
  ~Process() {
    if (running()) {
      Signal(SIGKILL);
      Wait(std::chrono::seconds(10));
    }
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  pid_t pid() const { return pid_; }
  bool running() const { return pid_ > 0 && !status_; }
  void Signal(int sig) const {
    if (running()) ::kill(pid_, sig);
  }

  // The exit code (or 128 + signal), or nullopt if still running after
  // `timeout`.
  std::optional<int> Wait(std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (!status_) {
      int st = 0;
      const pid_t r = ::waitpid(pid_, &st, WNOHANG);
      if (r == pid_) {
        status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
        break;
      }
      if (r < 0 || std::chrono::steady_clock::now() >= end) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return status_;
  }

  std::string out() const { return ReadWholeFile(out_); }
  std::string err() const { return ReadWholeFile(err_); }

  // Waits until stderr holds a line containing `needle` after byte `from`
  // and returns that line; nullopt on timeout or if the process exited.
  std::optional<std::string> WaitForErrLine(const std::string& needle,
                                            std::chrono::milliseconds timeout,
                                            std::size_t from = 0) {
    std::optional<std::string> line;
    WaitFor(
        [&] {
          const std::string text = err();
          const std::size_t at = text.size() > from ? text.find(needle, from) : std::string::npos;
          if (at != std::string::npos) {
            const std::size_t b = text.rfind('\n', at);
            const std::size_t e = text.find('\n', at);
            if (e != std::string::npos) {
              const std::size_t start = b == std::string::npos ? 0 : b + 1;
              line = text.substr(start, e - start);
              return true;
            }
          }
          return Wait(std::chrono::milliseconds(0)).has_value();  // exited: no line
        },
        timeout, std::chrono::milliseconds(20));
    return line;
  }

 private:
  pid_t pid_ = -1;
  std::string out_, err_;
  std::optional<int> status_;
};

}  // namespace servodrift::test_support
