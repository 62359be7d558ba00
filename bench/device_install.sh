#!/usr/bin/env bash
# On the GPU machine (parts made by bench/device_wheels.sh): joins the bundle that the three calls copied
# to /tmp/wparts (b.0 b.1 b.2: the Warp wheel without warp.so, and warp.so xz-compressed) and installs
# every wheel into /tmp/site.
set -euo pipefail
p=/tmp/wparts
for k in 0 1 2; do [ -f $p/b.$k ] || { echo "missing $p/b.$k: the machine was replaced; start again from p0" >&2; exit 3; }; done
rm -rf /tmp/wb && mkdir -p /tmp/wb /tmp/site
cat $p/b.0 $p/b.1 $p/b.2 | tar -C /tmp/wb -xf -
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $p/*.whl
rm -rf /tmp/site/warp /tmp/site/warp_lang-*.dist-info
python3 -m zipfile -e /tmp/wb/w.zip /tmp/site
python3 -c "import lzma, shutil; shutil.copyfileobj(lzma.open('/tmp/wb/warp.so.xz'), open('/tmp/site/warp/bin/warp.so', 'wb'), 1 << 24)"
if [ -d $p/git ]; then rm -rf /tmp/gitpy && cp -r $p/git /tmp/gitpy; fi
PYTHONPATH=/tmp/site python3 -c "import warp, newton, mujoco_warp, rsl_rl; print('installed: warp', warp.__version__, 'newton', newton.__version__)"
