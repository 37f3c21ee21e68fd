// The pass/fail counters and CHECK of the C++ test programs (tests/cpp/*.cpp).
#pragma once

#include <cstdio>

namespace test {

inline int passed = 0;
inline int failed = 0;

/// Hook that prints more after a failure (the binding test prints the library's last error).
inline void (*on_failure)() = nullptr;

inline void check(bool ok, const char *what, int line) {
    if (ok) {
        passed++;
    } else {
        failed++;
        std::printf("FAILED line %d: %s\n", line, what);
        if (on_failure) on_failure();
    }
}

} // namespace test

#define CHECK(c) ::test::check(static_cast<bool>(c), #c, __LINE__)
