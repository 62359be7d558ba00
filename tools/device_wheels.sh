#!/usr/bin/env bash
# Pack the wheels the GPU machine lacks into parts .whl6/p0 .. .whl6/pN, each small enough to travel
# in one device call beside the tracked tree (a call carries 64 MiB in all). warp.so (115 MB deflated
# inside the wheel) travels xz-compressed (81 MB); p0 holds the other wheels loose, so the first call can
# run the stages that need no Warp (dataset, tvae) at once. The number of parts follows from the tree:
# three while it was under about 12 MB, four with the 17.6 MB of the ninth session's artefacts, three
# again once the unused parts of the MuJoCo and Warp wheels were dropped (eleventh session).
# First, to need fewer parts: bash tools/device_lean.sh hide KEEP (restore after the lending).
# Usage: bash tools/device_wheels.sh DIR   (DIR: the wheels, e.g. pip download ... -d DIR, as in
# ../shared/device/prepare-wheels.sh). Calls, back to back on one machine (the script prints them):
#   carry [".whl6/p0"]  mkdir -p /tmp/wparts && cp .whl6/p0/* /tmp/wparts/ [&& mujoco-only work]
#   carry [".whl6/pK"]  mkdir -p /tmp/wparts && cp .whl6/pK/* /tmp/wparts/          (each middle part)
#   carry [".whl6/pN"]  mkdir -p /tmp/wparts && cp -r .whl6/pN/* /tmp/wparts/ && bash .whl6/pN/install.sh && ...
# The pinned set for the device's Python 3.12 (what the sessions used):
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
#     --platform manylinux2014_x86_64 -d DIR warp-lang==1.19.0 newton==1.8.0 mujoco==3.17.0 \
#     mujoco-warp==3.17.0 rsl-rl-lib==5.5.1 tensordict==0.15.7 pyvers==0.2.3
#   GitPython: pip download --no-deps -d G GitPython gitdb smmap; unzip each into GITPY; drop *.dist-info
# install.sh is tools/device_install.sh; it puts GitPython (for rsl-rl's logger) in /tmp/gitpy when
# GITPY (a directory with the git, gitdb and smmap packages) was given here.
# PART_BYTES (default: 64 MiB less the tracked tree, GitPython and 2 MB of slack) caps each part; the
# tree grows with the shipped artefacts, so re-run this after adding files under pretrained/.
set -euo pipefail
dl="$1"; root="$(git rev-parse --show-toplevel)"; cd "$root"
tree=$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1 || true)  # files missing here do not travel either
gitpy=$( [ -n "${GITPY:-}" ] && du -sb "$GITPY" | cut -f1 || echo 0)
part=${PART_BYTES:-$(( 67108864 - tree - gitpy - 2000000 ))}
grep -qx '/.whl6/' .git/info/exclude 2>/dev/null || echo '/.whl6/' >> .git/info/exclude
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
rm -rf .whl6 && mkdir -p .whl6/p0
# usd-core and trimesh serve the USD export, which runs on the CPU: they stay behind (29 MB).
ls "$dl"/*.whl | grep -v -e warp_lang -e usd_core -e trimesh | xargs -I{} cp {} .whl6/p0/
# Nothing here imports MuJoCo's experimental viewer/studio or its Filament renderer (17.6 MB of the
# 26.6 MB wheel), nor Warp's examples and tests: dropping them makes three parts instead of four.
for w in .whl6/p0/mujoco-*.whl; do zip -q -d "$w" 'mujoco/experimental/*' 'mujoco/_render_filament*' || true; done
# Newton's and MuJoCo-Warp's tests, examples and test meshes (6.4 MB) are never imported by a stage (Newton
# reads its example assets lazily, for USD demos only); dropping them keeps four parts at a 34 MB tree.
for w in .whl6/p0/newton-*.whl; do zip -q -d "$w" 'newton/tests/*' 'newton/examples/*' || true; done
for w in .whl6/p0/mujoco_warp-*.whl; do zip -q -d "$w" 'mujoco_warp/test_data/*' 'mujoco_warp/*_test.py' 'mujoco_warp/*/*_test.py' || true; done
whl="$(ls "$dl"/warp_lang-*.whl)"
cp "$whl" "$tmp/w.zip" && zip -q -d "$tmp/w.zip" warp/bin/warp.so 'warp/examples/*' 'warp/tests/*'
unzip -q -p "$whl" warp/bin/warp.so | xz -T0 -6 > "$tmp/warp.so.xz"
tar -C "$tmp" -cf "$tmp/bundle.tar" w.zip warp.so.xz
total=$(du -b "$tmp/bundle.tar" | cut -f1)
room=$(( part - $(du -cb .whl6/p0/*.whl | tail -1 | cut -f1) ))
[ "$room" -gt 0 ] || { echo "the loose wheels alone exceed a part ($part bytes): the tree is too large" >&2; exit 4; }
chunk() { dd if="$tmp/bundle.tar" of="$3" bs=1M iflag=skip_bytes,count_bytes skip="$1" count="$2" status=none; }
chunk 0 "$room" .whl6/p0/b.0
k=0; off=$room
while [ "$off" -lt "$total" ]; do
  k=$((k + 1)); mkdir -p ".whl6/p$k"; chunk "$off" "$part" ".whl6/p$k/b.$k"; off=$((off + part))
done
last=".whl6/p$k"
echo "$((k + 1))" > "$last/num_parts"
cp tools/device_install.sh "$last/install.sh"
[ -n "${GITPY:-}" ] && cp -r "$GITPY" "$last/git"
du -sb .whl6/p*
echo "part cap $part bytes (tree $tree, GitPython $gitpy): $((k + 1)) parts, install with bash $last/install.sh"
