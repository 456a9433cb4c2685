#!/usr/bin/env bash
# Fetches what the `mujoco` cargo feature needs (ptrank-envs' Hopper, HalfCheetah and Ant):
#
#   third_party/mujoco/lib/libmujoco.so.3.17.0   MuJoCo 3.17.0, from PyPI's mujoco==3.17.0 wheel
#   third_party/mujoco/lib/libmujoco.so          symlink to it (what the linker looks for)
#   third_party/mujoco/assets/{hopper,half_cheetah,ant}.xml
#                                                the v5 models, from PyPI's gymnasium==1.4.0 wheel
#   third_party/mujoco/licenses/                 the two wheels' licence files
#
# Nothing of it is committed (/third_party/ is git-ignored); .cargo/config.toml points
# MUJOCO_DYNAMIC_LINK_DIR and PTRANK_MUJOCO_ASSETS at these folders.
#
# Usage: scripts/setup-mujoco.sh            (needs python3 with pip, or the wheels at hand)
#   PYTHON=/path/to/python   the Python whose pip downloads the wheels (default python3)
#   PTRANK_MUJOCO_WHEELS=dir take the wheels from dir if they are there (sha256 still checked)
#
# Idempotent: files already in place with the expected sha256 are kept, nothing is downloaded.
set -euo pipefail

MUJOCO_VERSION=3.17.0
GYMNASIUM_VERSION=1.4.0
MUJOCO_WHEEL=mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
MUJOCO_WHEEL_SHA256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
GYMNASIUM_WHEEL=gymnasium-1.4.0-py3-none-any.whl
GYMNASIUM_WHEEL_SHA256=1cb947c59e7c72d8eabb2c2274c00cd20948e69f8452a9ef4092223be24fdf0e
LIB=libmujoco.so.3.17.0
LIB_SHA256=23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad
# name:sha256 of each model file, as the gymnasium 1.4.0 wheel ships it.
XMLS=(
  hopper.xml:3ce93a055ffdcd83c0c701d2400768e40d2cbb9532f3c4ae33377c27f8b39f9e
  half_cheetah.xml:11797a5d69e8ac955e89ca6fdd3a0087f1c990094fda401ac51420de1b6c5494
  ant.xml:cd5f83ef0ea35b0969e65d360c5bacd5b74ccaef6b27e4433b5168c605e3e2be
)

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
DEST="$ROOT/third_party/mujoco"
PYTHON=${PYTHON:-python3}

say() { printf 'setup-mujoco: %s\n' "$*"; }
die() { printf 'setup-mujoco: error: %s\n' "$*" >&2; exit 1; }

sha_of() { sha256sum "$1" | cut -d' ' -f1; }
# has_sha FILE SHA: FILE exists and its sha256 is SHA.
has_sha() { [[ -f "$1" ]] && [[ "$(sha_of "$1")" == "$2" ]]; }

case "$(uname -s)/$(uname -m)" in
  Linux/x86_64) ;;
  *) die "only Linux x86_64 is supported (the wheel is manylinux x86_64); this is $(uname -s)/$(uname -m)" ;;
esac
command -v sha256sum >/dev/null || die "sha256sum not found (coreutils)"

lib_ok() {
  has_sha "$DEST/lib/$LIB" "$LIB_SHA256" && [[ "$(readlink "$DEST/lib/libmujoco.so" 2>/dev/null)" == "$LIB" ]]
}
assets_ok() {
  local entry
  for entry in "${XMLS[@]}"; do
    has_sha "$DEST/assets/${entry%%:*}" "${entry#*:}" || return 1
  done
}

if lib_ok && assets_ok; then
  say "up to date: MuJoCo $MUJOCO_VERSION in $DEST/lib, gymnasium $GYMNASIUM_VERSION models in $DEST/assets"
  exit 0
fi

command -v "$PYTHON" >/dev/null || die "$PYTHON not found; set PYTHON to a Python 3 with pip"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

# fetch WHEEL SHA REQUIREMENT: puts WHEEL, checked, into $WORK.
fetch() {
  local wheel=$1 sha=$2 req=$3
  if [[ -n "${PTRANK_MUJOCO_WHEELS:-}" && -f "$PTRANK_MUJOCO_WHEELS/$wheel" ]]; then
    say "using $PTRANK_MUJOCO_WHEELS/$wheel"
    cp "$PTRANK_MUJOCO_WHEELS/$wheel" "$WORK/"
  else
    say "downloading $req from PyPI (pip download)"
    "$PYTHON" -m pip download --quiet --no-deps --only-binary=:all: \
      --platform manylinux_2_28_x86_64 --python-version 3.11 --implementation cp --abi cp311 \
      --dest "$WORK" "$req" || die "pip download $req failed (is PyPI reachable? or set PTRANK_MUJOCO_WHEELS)"
  fi
  [[ -f "$WORK/$wheel" ]] || die "pip did not produce $wheel (got: $(ls "$WORK"))"
  local got
  got=$(sha_of "$WORK/$wheel")
  [[ "$got" == "$sha" ]] || die "$wheel has sha256 $got, expected $sha"
}

# extract WHEEL MEMBER TARGET: copies one file out of a wheel (a zip) to TARGET.
extract() {
  "$PYTHON" - "$WORK/$1" "$2" "$3" <<'EOF' || die "could not extract $2 from $1"
import shutil, sys, zipfile
wheel, member, target = sys.argv[1:]
with zipfile.ZipFile(wheel) as z, z.open(member) as src, open(target, "wb") as dst:
    shutil.copyfileobj(src, dst)
EOF
}

mkdir -p "$DEST/lib" "$DEST/assets" "$DEST/licenses"

if lib_ok; then
  say "up to date: $DEST/lib/$LIB"
else
  fetch "$MUJOCO_WHEEL" "$MUJOCO_WHEEL_SHA256" "mujoco==$MUJOCO_VERSION"
  extract "$MUJOCO_WHEEL" "mujoco/$LIB" "$WORK/$LIB"
  [[ "$(sha_of "$WORK/$LIB")" == "$LIB_SHA256" ]] || die "$LIB in $MUJOCO_WHEEL has an unexpected sha256"
  chmod 755 "$WORK/$LIB"
  mv -f "$WORK/$LIB" "$DEST/lib/$LIB"
  # The wheel has no unversioned name; the linker (-lmujoco) needs one.
  ln -sfn "$LIB" "$DEST/lib/libmujoco.so"
  extract "$MUJOCO_WHEEL" "mujoco-$MUJOCO_VERSION.dist-info/licenses/LICENSE" "$DEST/licenses/mujoco-LICENSE"
  extract "$MUJOCO_WHEEL" "mujoco-$MUJOCO_VERSION.dist-info/licenses/LICENSES_THIRD_PARTY.md" \
    "$DEST/licenses/mujoco-LICENSES_THIRD_PARTY.md"
  say "installed MuJoCo $MUJOCO_VERSION: $DEST/lib/$LIB (+ libmujoco.so symlink)"
fi

if assets_ok; then
  say "up to date: $DEST/assets"
else
  fetch "$GYMNASIUM_WHEEL" "$GYMNASIUM_WHEEL_SHA256" "gymnasium==$GYMNASIUM_VERSION"
  for entry in "${XMLS[@]}"; do
    name=${entry%%:*}
    extract "$GYMNASIUM_WHEEL" "gymnasium/envs/mujoco/assets/$name" "$WORK/$name"
    [[ "$(sha_of "$WORK/$name")" == "${entry#*:}" ]] || die "$name in $GYMNASIUM_WHEEL has an unexpected sha256"
    mv -f "$WORK/$name" "$DEST/assets/$name"
  done
  extract "$GYMNASIUM_WHEEL" "gymnasium-$GYMNASIUM_VERSION.dist-info/licenses/LICENSE" "$DEST/licenses/gymnasium-LICENSE"
  say "installed gymnasium $GYMNASIUM_VERSION models: $DEST/assets/{hopper,half_cheetah,ant}.xml"
fi

cat >"$DEST/VERSIONS" <<EOF
mujoco $MUJOCO_VERSION: lib/$LIB from $MUJOCO_WHEEL (sha256 $MUJOCO_WHEEL_SHA256)
gymnasium $GYMNASIUM_VERSION: assets/*.xml from $GYMNASIUM_WHEEL (sha256 $GYMNASIUM_WHEEL_SHA256)
written by scripts/setup-mujoco.sh
EOF

lib_ok && assets_ok || die "post-check failed; remove $DEST and run again"
say "done. Try: cargo test --release -p ptrank-envs --features mujoco --test mujoco"
