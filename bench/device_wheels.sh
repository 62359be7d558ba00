#!/usr/bin/env bash
# Pack the wheels the GPU machine lacks into three parts (.whl6/p0..p2), so that each
# fits one device call beside the tracked tree (the call carries 64 MiB in all). ../shared/device's
# recipe needs five 45 MiB parts; this one needs three because warp.so (115 MB deflated inside the
# wheel) travels xz-compressed (81 MB), and p0 holds mujoco loose, so the first call can run the
# stages that need no Warp (dataset, tvae) at once.
# Usage: bash bench/device_wheels.sh DIR   (DIR: the wheels, e.g. pip download ... -d DIR, as in
# ../shared/device/prepare-wheels.sh). Calls, back to back on one machine:
#   carry [".whl6/p0"]  mkdir -p /tmp/wparts && cp .whl6/p0/* /tmp/wparts/ [&& mujoco-only work]
#   carry [".whl6/p1"]  mkdir -p /tmp/wparts && cp .whl6/p1/* /tmp/wparts/
#   carry [".whl6/p2"]  mkdir -p /tmp/wparts && cp -r .whl6/p2/* /tmp/wparts/ && bash .whl6/p2/install.sh && ...
# install.sh is bench/device_install.sh; it puts GitPython (for rsl-rl's logger) in /tmp/gitpy when
# GITPY (a directory with the git, gitdb and smmap packages) was given here.
# PART_BYTES (default: 64 MiB less the tracked tree, GitPython and 2 MB of slack) caps each part; the
# tree grows with the shipped artefacts, so re-run this after adding files under pretrained/.
set -euo pipefail
dl="$1"; root="$(git rev-parse --show-toplevel)"; cd "$root"
tree=$(git ls-files -z | xargs -0 du -cb 2>/dev/null | tail -1 | cut -f1)
gitpy=$( [ -n "${GITPY:-}" ] && du -sb "$GITPY" | cut -f1 || echo 0)
part=${PART_BYTES:-$(( 67108864 - tree - gitpy - 2000000 ))}
grep -qx '/.whl6/' .git/info/exclude 2>/dev/null || echo '/.whl6/' >> .git/info/exclude
tmp="$(mktemp -d)"; trap 'rm -rf "$tmp"' EXIT
rm -rf .whl6 && mkdir -p .whl6/p0 .whl6/p1 .whl6/p2
ls "$dl"/*.whl | grep -v warp_lang | xargs -I{} cp {} .whl6/p0/
whl="$(ls "$dl"/warp_lang-*.whl)"
cp "$whl" "$tmp/w.zip" && zip -q -d "$tmp/w.zip" warp/bin/warp.so
unzip -q -p "$whl" warp/bin/warp.so | xz -T0 -6 > "$tmp/warp.so.xz"
tar -C "$tmp" -cf "$tmp/bundle.tar" w.zip warp.so.xz
room=$(( part - $(du -cb .whl6/p0/*.whl | tail -1 | cut -f1) ))
chunk() { dd if="$tmp/bundle.tar" of="$3" bs=1M iflag=skip_bytes,count_bytes skip="$1" count="$2" status=none; }
chunk 0 "$room" .whl6/p0/b.0
chunk "$room" "$part" .whl6/p1/b.1
chunk $((room + part)) 200000000 .whl6/p2/b.2
cp bench/device_install.sh .whl6/p2/install.sh
[ -n "${GITPY:-}" ] && cp -r "$GITPY" .whl6/p2/git
du -sb .whl6/p*
echo "part cap $part bytes (tree $tree, GitPython $gitpy)"
[ $(du -sb .whl6/p2 | cut -f1) -le $((part + gitpy + 1000000)) ] || { echo "p2 is larger than a part: the bundle needs a fourth part" >&2; exit 4; }
