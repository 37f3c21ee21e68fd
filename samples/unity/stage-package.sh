#!/usr/bin/env bash
# Stages what the Unity package needs but git does not carry: the C# binding
# (bindings/csharp/Rsmt.cs, one source of truth) and the native libraries that have been built.
# Run it from anywhere after `cargo build --release -p rsmt` (and any cross builds); it copies
#   target/release/librsmt.so                       -> Runtime/Plugins/Linux/x86_64/
#   target/{x86_64,aarch64}-apple-darwin/release/librsmt.dylib, as one universal
#     librsmt.dylib (lipo)                          -> Runtime/Plugins/macOS/
#   target/x86_64-pc-windows-gnu/release/rsmt.dll   -> Runtime/Plugins/Windows/x86_64/
#   target/x86_64-pc-windows-msvc/release/rsmt.dll  -> Runtime/Plugins/Windows/x86_64/
#   target/aarch64-apple-ios/release/librsmt.a      -> Runtime/Plugins/iOS/
#   target/aarch64-linux-android/release/librsmt.so -> Runtime/Plugins/Android/arm64-v8a/
# and says which it found. The .meta files with each library's import settings are committed;
# the macOS one says "AnyCPU" (Intel and Apple silicon), so a single-architecture
# target/release/librsmt.dylib is not staged (the script says how to build both).
# CARGO_TARGET_DIR (default: the repository's target/) and RSMT_PACKAGE_DIR (default:
# com.rsmt.transitions/ next to this script) say where it reads and writes.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
. "$repo/samples/native-libs.sh"
target="${CARGO_TARGET_DIR:-$repo/target}"
pkg="${RSMT_PACKAGE_DIR:-$here/com.rsmt.transitions}"
plugins="$pkg/Runtime/Plugins"
mkdir -p "$plugins/Linux/x86_64" "$plugins/macOS" "$plugins/Windows/x86_64" "$plugins/iOS" \
  "$plugins/Android/arm64-v8a"
cp "$repo/bindings/csharp/Rsmt.cs" "$pkg/Runtime/Rsmt.cs"
echo "staged Runtime/Rsmt.cs"
found=0
status=0
stage() {
  if [ -f "$target/$1" ]; then
    cp "$target/$1" "$plugins/$2/"
    echo "staged $1 -> Runtime/Plugins/$2/"
    found=$((found + 1))
  fi
}
stage release/librsmt.so Linux/x86_64
if universal_dylib "$target" "$plugins/macOS/librsmt.dylib"; then
  found=$((found + 1))
elif [ -f "$target/release/librsmt.dylib" ]; then
  echo "not staged: $target/release/librsmt.dylib has one architecture, the macOS plugin is for both; build" >&2
  universal_dylib_help
  status=1
fi
stage x86_64-pc-windows-gnu/release/rsmt.dll Windows/x86_64
stage x86_64-pc-windows-msvc/release/rsmt.dll Windows/x86_64
stage aarch64-apple-ios/release/librsmt.a iOS
stage aarch64-linux-android/release/librsmt.so Android/arm64-v8a
if [ "$found" = 0 ]; then
  echo "no native library found in $target: run 'cargo build --release -p rsmt' (or a cross build) first" >&2
  exit 1
fi
exit "$status"
