#!/usr/bin/env bash
# Stages what the Unity package needs but git does not carry: the C# binding
# (bindings/csharp/Rsmt.cs, one source of truth) and the native libraries that have been built.
# Run it from anywhere after `cargo build --release` (and any cross builds); it copies
#   target/release/librsmt.so                       -> Runtime/Plugins/Linux/x86_64/
#   target/release/librsmt.dylib                    -> Runtime/Plugins/macOS/
#   target/x86_64-pc-windows-gnu/release/rsmt.dll   -> Runtime/Plugins/Windows/x86_64/
#   target/x86_64-pc-windows-msvc/release/rsmt.dll  -> Runtime/Plugins/Windows/x86_64/
#   target/aarch64-apple-ios/release/librsmt.a      -> Runtime/Plugins/iOS/
#   target/aarch64-linux-android/release/librsmt.so -> Runtime/Plugins/Android/arm64-v8a/
# and says which it found. The .meta files with each library's import settings are committed.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
pkg="$here/com.rsmt.transitions"
cp "$repo/bindings/csharp/Rsmt.cs" "$pkg/Runtime/Rsmt.cs"
echo "staged Runtime/Rsmt.cs"
found=0
stage() {
  if [ -f "$repo/$1" ]; then
    cp "$repo/$1" "$pkg/Runtime/Plugins/$2/"
    echo "staged $1 -> Runtime/Plugins/$2/"
    found=$((found + 1))
  fi
}
stage target/release/librsmt.so Linux/x86_64
stage target/release/librsmt.dylib macOS
stage target/x86_64-pc-windows-gnu/release/rsmt.dll Windows/x86_64
stage target/x86_64-pc-windows-msvc/release/rsmt.dll Windows/x86_64
stage target/aarch64-apple-ios/release/librsmt.a iOS
stage target/aarch64-linux-android/release/librsmt.so Android/arm64-v8a
if [ "$found" = 0 ]; then
  echo "no native library found: run 'cargo build --release' (or a cross build) first" >&2
  exit 1
fi
