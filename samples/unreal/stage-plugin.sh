#!/usr/bin/env bash
# Stages what the Unreal plugin needs but git does not carry: the headers (include/rsmt.h,
# bindings/cpp/rsmt.hpp, one source of truth each) into Source/ThirdParty/RsmtLibrary/include,
# and the built libraries into Binaries/ThirdParty/RsmtLibrary/<platform>:
#   target/release/librsmt.so                       -> Linux/
#   target/release/librsmt.dylib                    -> Mac/
#   target/x86_64-pc-windows-msvc/release/rsmt.dll (+ rsmt.dll.lib) -> Win64/
# Then copy samples/unreal/Rsmt into your project's Plugins/ folder.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
plugin="$here/Rsmt"
inc="$plugin/Source/ThirdParty/RsmtLibrary/include"
bin="$plugin/Binaries/ThirdParty/RsmtLibrary"
mkdir -p "$inc" "$bin/Linux" "$bin/Mac" "$bin/Win64"
cp "$repo/include/rsmt.h" "$repo/bindings/cpp/rsmt.hpp" "$inc/"
echo "staged rsmt.h, rsmt.hpp"
found=0
stage() {
  if [ -f "$repo/$1" ]; then
    cp "$repo/$1" "$bin/$2/"
    echo "staged $1 -> Binaries/ThirdParty/RsmtLibrary/$2/"
    found=$((found + 1))
  fi
}
stage target/release/librsmt.so Linux
stage target/release/librsmt.dylib Mac
stage target/x86_64-pc-windows-msvc/release/rsmt.dll Win64
stage target/x86_64-pc-windows-msvc/release/rsmt.dll.lib Win64
if [ "$found" = 0 ]; then
  echo "no native library found: run 'cargo build --release' first" >&2
  exit 1
fi
