/* A stand-in for Windows' bcryptprimitives.dll, for running Windows test programs under Wine 8
 * (Debian bookworm's wine64) only: Rust's std (1.78 and later) imports ProcessPrng from
 * bcryptprimitives.dll, which Wine 8 lacks, so rsmt.dll fails to load (error 126). This DLL
 * exports ProcessPrng and forwards it to BCryptGenRandom with the system RNG. Real Windows
 * (10 and later) has the DLL; never ship this one.
 *
 * x86_64-w64-mingw32-gcc -shared -O2 -o bcryptprimitives.dll bcryptprimitives.c -lbcrypt -Wl,--kill-at */
#include <windows.h>
#include <bcrypt.h>

__declspec(dllexport) BOOL WINAPI ProcessPrng(PBYTE data, SIZE_T len) {
    while (len > 0) {
        ULONG chunk = len > 0x40000000u ? 0x40000000u : (ULONG)len;
        if (!BCRYPT_SUCCESS(BCryptGenRandom(NULL, data, chunk, BCRYPT_USE_SYSTEM_PREFERRED_RNG)))
            return FALSE;
        data += chunk;
        len -= chunk;
    }
    return TRUE;
}
