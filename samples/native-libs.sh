# Helpers for the engine samples' staging scripts (sourced by samples/unity/stage-package.sh
# and samples/unreal/stage-plugin.sh): names and architectures of the staged native library.

# The SONAME of an ELF shared library (empty when it has none).
soname() { objdump -p "$1" | awk '$1 == "SONAME" { print $2 }'; }

# Gives a staged ELF library the SONAME librsmt.so (patchelf), unless it has it already; fails,
# saying how to build it with the name, when it cannot.
fix_soname() {
  local lib=$1 have
  have=$(soname "$lib")
  [ "$have" = librsmt.so ] && return 0
  if command -v patchelf >/dev/null; then
    patchelf --set-soname librsmt.so "$lib"
    echo "  set SONAME librsmt.so (was '${have:-none}')"
    return 0
  fi
  echo "$lib has SONAME '${have:-none}', not librsmt.so, and patchelf is not installed; build with" >&2
  echo "  cargo rustc --release --lib -- -C link-arg=-Wl,-soname,librsmt.so" >&2
  return 1
}

# Gives a staged Mach-O library the install name @rpath/librsmt.dylib and signs it again
# (ad hoc: arm64 macOS refuses to load a library whose signature the change broke).
fix_install_name() {
  if ! command -v install_name_tool >/dev/null; then
    echo "$1: install_name_tool (Xcode command line tools) is missing; build with" >&2
    echo "  cargo rustc --release --lib -- -C link-arg=-Wl,-install_name,@rpath/librsmt.dylib" >&2
    return 1
  fi
  install_name_tool -id @rpath/librsmt.dylib "$1"
  if command -v codesign >/dev/null; then
    codesign --force --sign - "$1"
  fi
  echo "  set install name @rpath/librsmt.dylib"
}

# Writes a universal (x86_64 + arm64) librsmt.dylib to $2 from the two Apple targets' release
# builds under the target directory $1; returns 1, writing nothing, when either build is missing.
universal_dylib() {
  local x86="$1/x86_64-apple-darwin/release/librsmt.dylib"
  local arm="$1/aarch64-apple-darwin/release/librsmt.dylib"
  [ -f "$x86" ] && [ -f "$arm" ] || return 1
  lipo -create "$x86" "$arm" -output "$2"
  echo "staged a universal librsmt.dylib (lipo: $x86 + $arm)"
}

# How to build what universal_dylib needs.
universal_dylib_help() {
  echo "  rustup target add x86_64-apple-darwin aarch64-apple-darwin" >&2
  echo "  cargo build --release -p rsmt --target x86_64-apple-darwin && cargo build --release -p rsmt --target aarch64-apple-darwin" >&2
}
