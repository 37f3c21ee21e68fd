// The pass/fail counters and CHECK of the C++ test programs (tests/cpp/*.cpp).
#pragma once

#include <cstdio>

namespace test {

inline int passed = 0;
inline int failed = 0;

/// Hook that prints more after a failure (the binding test prints the library's last error).
inline void (*on_failure)() = nullptr;

/// Counts one check (not named check: engine_macros_test.cpp uses CHECK where Unreal's check()
/// macro is defined).
inline void record(bool ok, const char *what, int line) {
    if (ok) {
        passed++;
    } else {
        failed++;
        std::printf("FAILED line %d: %s\n", line, what);
        if (on_failure) on_failure();
    }
}

} // namespace test

#define CHECK(c) ::test::record(static_cast<bool>(c), #c, __LINE__)
