// Waiting on a condition instead of sleeping for a guessed time: a test
// that needs another thread or process to reach a state polls for that
// state, so it neither fails on a slow machine nor waits longer than needed.
#pragma once

#include <chrono>
#include <thread>

namespace servodrift::test_support {

// Calls `pred()` on this thread every `poll` until it returns true (true) or
// `timeout` has passed since the call (false). `pred` must be safe to call
// while the threads it observes run (atomics, locked getters, requests).
template <class Pred>
bool WaitFor(Pred&& pred, std::chrono::milliseconds timeout = std::chrono::seconds(5),
             std::chrono::milliseconds poll = std::chrono::milliseconds(5)) {
  const auto end = std::chrono::steady_clock::now() + timeout;
  while (!pred()) {
    if (std::chrono::steady_clock::now() >= end) return false;
    std::this_thread::sleep_for(poll);
  }
  return true;
}

}  // namespace servodrift::test_support
