# Sourced by .ci/run and benches/sweep.sh: installs what the Mitsuba 3 scripts
# need on a fresh machine and exports DRJIT_LIBLLVM_PATH.
# Mitsuba 3.9.1 from PyPI; LLVM 19 for its llvm_ad_rgb variant where Debian
# has it (bookworm does), else the scripts fall back to scalar_rgb and say so.
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && [ ! -e /usr/lib/x86_64-linux-gnu/libLLVM-19.so ]; then
    (apt-get update -qq && apt-get install -y -qq libllvm19 >/dev/null) \
        || echo "libllvm19 could not be installed: Mitsuba uses LLVM 15 if present, else scalar_rgb"
fi
# LLVM 15 (on the base image) also works with drjit 1.5; LLVM 14 does not.
for lib in /usr/lib/x86_64-linux-gnu/libLLVM-19.so /usr/lib/llvm-19/lib/libLLVM-19.so \
           /usr/lib/x86_64-linux-gnu/libLLVM-15.so; do
    if [ -e "$lib" ]; then export DRJIT_LIBLLVM_PATH="$lib"; break; fi
done
python3 -m pip install -q --disable-pip-version-check -r "$(dirname "${BASH_SOURCE[0]}")/requirements.txt"
