#!/usr/bin/env bash
# glint cross build for aarch64-unknown-linux-gnu (the appliance's ARM boards) with Debian's
# cross toolchain, and the library unit tests run under qemu-user. No Docker.
#
#   bash cross/aarch64.sh               install what is missing, build, run, test
#   bash cross/aarch64.sh --no-install  fail instead of installing anything
#   bash cross/aarch64.sh --no-tests    build and smoke-run the binary only
#   bash cross/aarch64.sh --debug-tests unit tests in the test profile instead of release
#
# Everything cross-specific is set here through environment variables (linker, runner, C
# compiler and archiver for cc-built C code such as vendored libusb, clang arguments for
# bindgen), so native builds see no change, and the build goes to its own target dir
# ($CARGO_TARGET_DIR/cross, default target/cross) so native artifacts are not invalidated.
# Tests listed in cross/aarch64-skip.txt are skipped, each with its reason; the summary counts
# them. See cross/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO="$PWD"

TARGET=aarch64-unknown-linux-gnu
TRIPLE=aarch64-linux-gnu
SYSROOT=/usr/$TRIPLE
SKIP_FILE="$REPO/cross/aarch64-skip.txt"

install=1
tests=1
test_profile=release
for arg in "$@"; do
  case "$arg" in
    --no-install) install=0 ;;
    --no-tests) tests=0 ;;
    --debug-tests) test_profile="test" ;;
    -h | --help)
      awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
      exit 0
      ;;
    *)
      echo "aarch64.sh: unknown argument '$arg' (see --help)" >&2
      exit 2
      ;;
  esac
done

export CARGO_TERM_COLOR=never
t_start=$(date +%s)

# ---------------------------------------------------------------------------------------------
echo "== host packages (Debian)"
# gcc-aarch64-linux-gnu: linker and C compiler (cc crate: vendored libusb, ...)
# libc6-dev-arm64-cross, linux-libc-dev-arm64-cross: the aarch64 glibc and Linux UAPI headers
#   under $SYSROOT (bindgen reads linux/videodev2.h from there for v4l2-sys)
# libclang-dev: libclang for bindgen; file: checks the binary's architecture
# qemu-user (or qemu-user-static where only that exists): runs aarch64 binaries and tests
pkgs=("gcc-$TRIPLE" libc6-dev-arm64-cross linux-libc-dev-arm64-cross libclang-dev file)
qemu_bin=""
for q in qemu-aarch64 qemu-aarch64-static; do
  if command -v "$q" >/dev/null 2>&1; then
    qemu_bin=$q
    break
  fi
done

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q 'install ok installed'; }
has_candidate() {
  apt-cache policy "$1" 2>/dev/null | grep -q 'Candidate:' &&
    ! apt-cache policy "$1" 2>/dev/null | grep -q 'Candidate: (none)'
}

missing=()
for p in "${pkgs[@]}"; do
  installed "$p" || missing+=("$p")
done
if [ -z "$qemu_bin" ]; then
  if has_candidate qemu-user; then
    missing+=(qemu-user)
  else
    missing+=(qemu-user-static)
  fi
fi

if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$install" = 0 ]; then
    echo "missing: ${missing[*]} (run without --no-install, or apt-get install them)" >&2
    exit 1
  fi
  SUDO=""
  if [ "$(id -u)" != 0 ]; then SUDO=sudo; fi
  echo "installing: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  # Try with the current package lists first; refresh them only if that fails.
  if ! $SUDO apt-get install -y --no-install-recommends "${missing[@]}"; then
    $SUDO apt-get update
    $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
  fi
  for q in qemu-aarch64 qemu-aarch64-static; do
    if command -v "$q" >/dev/null 2>&1; then
      qemu_bin=$q
      break
    fi
  done
else
  echo "all present"
fi
if [ -z "$qemu_bin" ]; then
  echo "no qemu-aarch64 or qemu-aarch64-static after installing qemu" >&2
  exit 1
fi
"$qemu_bin" --version | head -1
"$TRIPLE-gcc" --version | head -1

echo "== rust target $TARGET"
if ! rustup target list --installed | grep -qx "$TARGET"; then
  if [ "$install" = 0 ]; then
    echo "rust target $TARGET missing (rustup target add $TARGET)" >&2
    exit 1
  fi
  rustup target add "$TARGET"
fi
cargo --version

# ---------------------------------------------------------------------------------------------
# Cross settings: environment only, keyed by the target triple, so host builds (build scripts,
# proc macros, native `cargo build`) are untouched.
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER="$TRIPLE-gcc"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="$qemu_bin -L $SYSROOT"
export CC_aarch64_unknown_linux_gnu="$TRIPLE-gcc"
export CXX_aarch64_unknown_linux_gnu="$TRIPLE-g++"
export AR_aarch64_unknown_linux_gnu="$TRIPLE-ar"
# bindgen: libclang targets aarch64 (bindgen passes --target); point it at the cross sysroot
# explicitly rather than relying on clang's detection of the gcc-cross install, so the
# headers are never the host's /usr/include.
export BINDGEN_EXTRA_CLANG_ARGS_aarch64_unknown_linux_gnu="--sysroot=$SYSROOT -isystem $SYSROOT/include"
# pkg-config is deliberately not allowed to cross (PKG_CONFIG_ALLOW_CROSS unset): it would
# hand out the host's x86_64 libraries. -sys crates that can vendor their C code (libusb1-sys)
# fall back to building it with the cross CC above.
unset PKG_CONFIG_ALLOW_CROSS
# The uvc_xu layout test compiles its C probe with the target's compiler.
export GLINT_TEST_CC="$TRIPLE-gcc"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$REPO/target}/cross"
echo "target dir: $CARGO_TARGET_DIR"

# ---------------------------------------------------------------------------------------------
echo "== cargo build --release --target $TARGET --bin glint"
t0=$(date +%s)
cargo build --locked --release --features realsense --target "$TARGET" --bin glint
build_s=$(($(date +%s) - t0))
bin="$CARGO_TARGET_DIR/$TARGET/release/glint"
file_out=$(file -b "$bin")
echo "file: $file_out"
case "$file_out" in
  *"ARM aarch64"*) ;;
  *)
    echo "the built binary is not an aarch64 ELF" >&2
    exit 1
    ;;
esac

echo "== glint under qemu"
$CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER "$bin" --version
$CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER "$bin" parts list

# ---------------------------------------------------------------------------------------------
passed=0 failed=0 ignored=0 skipped=0 test_build_s=0 test_run_s=0 test_rc=0
if [ "$tests" = 1 ]; then
  # The explicit skip list: one test path per line, '#' starts the reason. Never empty of
  # reasons: a line without one is an error.
  skip_args=()
  if [ -f "$SKIP_FILE" ]; then
    while IFS= read -r line; do
      name="${line%%#*}"
      name="$(echo "$name" | tr -d '[:space:]')"
      [ -z "$name" ] && continue
      case "$line" in
        *"#"*) ;;
        *)
          echo "$SKIP_FILE: '$name' has no reason ('# why')" >&2
          exit 1
          ;;
      esac
      echo "skipping $name: ${line#*#}"
      skip_args+=(--skip "$name")
      skipped=$((skipped + 1))
    done <"$SKIP_FILE"
  fi
  profile_args=()
  [ "$test_profile" = release ] && profile_args=(--release)

  echo "== cargo test --lib --target $TARGET ${profile_args[*]:-} (build)"
  t0=$(date +%s)
  cargo test --locked --lib --features realsense --target "$TARGET" "${profile_args[@]}" --no-run
  test_build_s=$(($(date +%s) - t0))

  echo "== cargo test --lib --target $TARGET ${profile_args[*]:-} (run under $qemu_bin)"
  log="$CARGO_TARGET_DIR/aarch64-test.log"
  t0=$(date +%s)
  set +e
  cargo test --locked --lib --features realsense --target "$TARGET" "${profile_args[@]}" -- --exact "${skip_args[@]}" 2>&1 |
    tee "$log"
  test_rc=${PIPESTATUS[0]}
  set -e
  test_run_s=$(($(date +%s) - t0))
  result=$(grep -E '^test result:' "$log" | tail -1 || true)
  passed=$(echo "$result" | sed -n 's/.* \([0-9]\+\) passed.*/\1/p')
  failed=$(echo "$result" | sed -n 's/.* \([0-9]\+\) failed.*/\1/p')
  ignored=$(echo "$result" | sed -n 's/.* \([0-9]\+\) ignored.*/\1/p')
  filtered=$(echo "$result" | sed -n 's/.* \([0-9]\+\) filtered out.*/\1/p')
  passed=${passed:-0} failed=${failed:-0} ignored=${ignored:-0} filtered=${filtered:-0}
  if [ "$filtered" != "$skipped" ]; then
    echo "warning: $skipped names in the skip list but $filtered tests filtered out" \
      "(a stale name in $SKIP_FILE?)" >&2
  fi
  if [ "$test_rc" != 0 ] && [ "$failed" = 0 ]; then failed="? (cargo test exit $test_rc)"; fi
fi

echo
echo "== summary ($TARGET)"
echo "binary:        $bin"
echo "file:          $file_out"
echo "build release: ${build_s}s"
if [ "$tests" = 1 ]; then
  echo "unit tests:    profile $test_profile, build ${test_build_s}s, run under qemu ${test_run_s}s"
  echo "               passed $passed, failed $failed, ignored $ignored, skipped $skipped (cross/aarch64-skip.txt)"
else
  echo "unit tests:    not run (--no-tests)"
fi
echo "wall time:     $(($(date +%s) - t_start))s"
if [ "$test_rc" != 0 ]; then
  echo "== cross FAILED (unit tests)"
  exit 1
fi
echo "== cross ok"
