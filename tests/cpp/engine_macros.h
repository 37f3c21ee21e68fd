// Stand-ins for the macros that Unreal (Misc/AssertionMacros.h, HAL/Platform.h,
// Math/UnrealMathUtility.h via CoreMinimal.h) and <windows.h> define, the way they define them:
// tests/cpp/engine_macros_test.cpp includes rsmt.hpp and RsmtRigMath.h after this, so any use
// of these names there fails to compile. The standard headers must come first: libstdc++, unlike
// MSVC's standard library, is not written to survive min/max macros.
#pragma once

#include <cstdlib>

// Unreal: assertion macros (function-like; empty arguments are legal, so `check()` expands).
#define check(expr) do { if (!(expr)) ::std::abort(); } while (0)
#define checkf(expr, ...) do { if (!(expr)) ::std::abort(); } while (0)
#define checkSlow(expr) check(expr)
#define verify(expr) do { if (!(expr)) ::std::abort(); } while (0)
#define verifyf(expr, ...) verify(expr)
#define ensure(expr) (!!(expr))
#define ensureMsgf(expr, ...) (!!(expr))
#define ensureAlways(expr) (!!(expr))
#define unimplemented() ::std::abort()
// Unreal: text, inlining, numbers.
#define TEXT(x) L##x
#define FORCEINLINE inline
#define CONSTEXPR constexpr
#define PI (3.1415926535897932f)
#define HALF_PI (1.57079632679f)
#define SMALL_NUMBER (1.e-8f)
#define KINDA_SMALL_NUMBER (1.e-4f)
#define BIG_NUMBER (3.4e+38f)
#define INDEX_NONE (-1)
#define UE_LOG(...)
#define PURE_VIRTUAL(func, ...) { ::std::abort(); }

// <windows.h> (minwindef.h, windef.h, wingdi.h, winnt.h, rpcndr.h, objbase.h, winbase.h),
// without NOMINMAX or WIN32_LEAN_AND_MEAN.
#define min(a, b) (((a) < (b)) ? (a) : (b))
#define max(a, b) (((a) > (b)) ? (a) : (b))
#define near
#define far
#define NEAR near
#define FAR far
#define IN
#define OUT
#define OPTIONAL
#define CONST const
#define VOID void
#define TRUE 1
#define FALSE 0
#define ERROR 0
#define NO_ERROR 0L
#define DELETE (0x00010000L)
#define ABSOLUTE 1
#define RELATIVE 2
#define TRANSPARENT 1
#define OPAQUE 2
#define interface struct
#define small char
#define hyper __int64
#define Yield()
#define GetObject GetObjectA
#define LoadImage LoadImageA
#define CreateFile CreateFileA
#define DrawText DrawTextA
#define GetMessage GetMessageA
#define SendMessage SendMessageA
#define RGB(r, g, b) ((r) | ((g) << 8) | ((b) << 16))
