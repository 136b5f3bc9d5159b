#!/usr/bin/env bash
# Screenshot of the Rerun viewer showing a run's embedded blueprint, headless (docs/design.md, section 5).
# Needs Debian's xvfb xauth mesa-vulkan-drivers libvulkan1.
# Usage: scripts/viewer_screenshot.sh RUN.rrd OUT.png [WIDTHxHEIGHT]
# The viewer binds its servers to loopback (rerun's default is 0.0.0.0, every interface).
set -euo pipefail
rrd=$1 out=$2 size=${3:-1400x860}
WGPU_BACKEND=vulkan xvfb-run -a -s "-screen 0 2000x1400x24" \
  rerun "$rrd" --bind 127.0.0.1 --window-size "$size" --screenshot-to "$out"
