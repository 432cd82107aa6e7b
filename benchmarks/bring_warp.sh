#!/usr/bin/env bash
# warp-lang 1.18.0 (MJX's Warp backend) brought to the card in two carried parts, since its 148 MB
# wheel is more than one command may take along. Made here once:
#   pip download --no-deps --only-binary=:all: --python-version 3.12 --platform manylinux_2_28_x86_64 warp-lang==1.18.0
#   unzip the wheel; xz -9 warp/bin/warp.so and split -b 40M it into .warp1/warp.so.xz.aa and
#   .warp2/warp.so.xz.ab; tar the rest (no examples, tests or warp-clang.so, the CPU compiler) into
#   .warp2/rest.tar.xz.
# Each command of one hold that carries a part runs this first: it appends the part to /tmp, and
# once both are there installs warp into /tmp/site (gpu.sh's PYTHONPATH). Idempotent.
set -uo pipefail
for part in .warp1/warp.so.xz.aa .warp2/warp.so.xz.ab; do
  mark=/tmp/warp_part.$(basename "$part")
  if [ -f "$part" ] && [ ! -f "$mark" ]; then cat "$part" >> /tmp/warp.so.xz.parts && touch "$mark"; fi
done
if [ -f /tmp/warp_part.warp.so.xz.aa ] && [ -f /tmp/warp_part.warp.so.xz.ab ] && [ -f .warp2/rest.tar.xz ] \
    && [ ! -f /tmp/site/warp/bin/warp.so ]; then
  mkdir -p /tmp/site && tar xJf .warp2/rest.tar.xz -C /tmp/site \
    && python3 -c "import lzma, shutil, sys; shutil.copyfileobj(lzma.open(sys.argv[1]), open(sys.argv[2], 'wb'))" \
      /tmp/warp.so.xz.parts /tmp/site/warp/bin/warp.so \
    && echo "warp-lang installed into /tmp/site"
fi
[ -f /tmp/site/warp/bin/warp.so ] || echo "warp-lang: $(ls /tmp/warp_part.* 2>/dev/null | wc -l) of 2 parts here"
