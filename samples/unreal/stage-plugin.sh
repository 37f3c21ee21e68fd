#!/usr/bin/env bash
# Stages what the Unreal plugin needs but git does not carry: the headers (include/rsmt.h,
# bindings/cpp/rsmt.hpp, one source of truth each) into Source/ThirdParty/RsmtLibrary/include,
# and the built libraries into Binaries/ThirdParty/RsmtLibrary/<platform>:
#   target/release/librsmt.so                        -> Linux/  (SONAME librsmt.so)
#   target/{x86_64,aarch64}-apple-darwin/release/librsmt.dylib, universal (lipo), else
#   target/release/librsmt.dylib                     -> Mac/    (install name @rpath/librsmt.dylib)
#   target/x86_64-pc-windows-msvc/release/rsmt.dll (+ rsmt.dll.lib) -> Win64/
# Then copy samples/unreal/Rsmt into your project's Plugins/ folder.
#
# The game executable records the library by its SONAME / install name and finds it through the
# rpath Unreal adds for the plugin's library folder. Cargo sets neither name, so the staged
# copies get theirs here (patchelf, install_name_tool), or the script fails saying how to build
# them with the names (samples/native-libs.sh).
# CARGO_TARGET_DIR (default: the repository's target/) and RSMT_PLUGIN_DIR (default: Rsmt/
# next to this script) say where it reads and writes.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
. "$repo/samples/native-libs.sh"
target="${CARGO_TARGET_DIR:-$repo/target}"
plugin="${RSMT_PLUGIN_DIR:-$here/Rsmt}"
inc="$plugin/Source/ThirdParty/RsmtLibrary/include"
bin="$plugin/Binaries/ThirdParty/RsmtLibrary"
mkdir -p "$inc" "$bin/Linux" "$bin/Mac" "$bin/Win64"
cp "$repo/include/rsmt.h" "$repo/bindings/cpp/rsmt.hpp" "$inc/"
echo "staged rsmt.h, rsmt.hpp"
found=0
# Copies target/$1 into Binaries/ThirdParty/RsmtLibrary/$2; false when it was not built.
stage() {
  [ -f "$target/$1" ] || return 1
  cp "$target/$1" "$bin/$2/"
  echo "staged $1 -> Binaries/ThirdParty/RsmtLibrary/$2/"
  found=$((found + 1))
}
if stage release/librsmt.so Linux; then
  fix_soname "$bin/Linux/librsmt.so"
fi
if universal_dylib "$target" "$bin/Mac/librsmt.dylib" || stage release/librsmt.dylib Mac; then
  found=$((found + 1))
  fix_install_name "$bin/Mac/librsmt.dylib"
fi
stage x86_64-pc-windows-msvc/release/rsmt.dll Win64 || :
stage x86_64-pc-windows-msvc/release/rsmt.dll.lib Win64 || :
if [ "$found" = 0 ]; then
  echo "no native library found in $target: run 'cargo build --release -p rsmt' first" >&2
  exit 1
fi
