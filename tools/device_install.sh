#!/usr/bin/env bash
# On the GPU machine (parts made by tools/device_wheels.sh): joins the bundle that the calls copied
# to /tmp/wparts (b.0 .. b.N: the Warp wheel without warp.so, and warp.so xz-compressed; num_parts, from
# the last part, says how many) and installs every wheel into /tmp/site.
set -euo pipefail
p=/tmp/wparts
n=$(cat $p/num_parts 2>/dev/null || echo 3)
parts=()
for k in $(seq 0 $((n - 1))); do
  [ -f $p/b.$k ] || { echo "missing $p/b.$k: the machine was replaced; start again from p0" >&2; exit 3; }
  parts+=($p/b.$k)
done
rm -rf /tmp/wb && mkdir -p /tmp/wb /tmp/site
cat "${parts[@]}" | tar -C /tmp/wb -xf -
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $p/*.whl
rm -rf /tmp/site/warp /tmp/site/warp_lang-*.dist-info
python3 -m zipfile -e /tmp/wb/w.zip /tmp/site
python3 -c "import lzma, shutil; shutil.copyfileobj(lzma.open('/tmp/wb/warp.so.xz'), open('/tmp/site/warp/bin/warp.so', 'wb'), 1 << 24)"
if [ -d $p/git ]; then rm -rf /tmp/gitpy && cp -r $p/git /tmp/gitpy; fi
PYTHONPATH=/tmp/site python3 -c "import warp, newton, mujoco_warp, rsl_rl; print('installed: warp', warp.__version__, 'newton', newton.__version__)"
