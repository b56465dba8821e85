#!/usr/bin/env bash
# The one prepared GPU check: CUDA output vs CPU fp32 on the fixtures, and full arl-ndp at 384×1248.
# Through the device tool, from the repository root (the device image already has torch, typer, rich,
# safetensors and OpenCV; nothing is installed):
#     bash benchmarks/gpu.sh            # writes $OUT/gpu.json and $OUT/gpu.log
# The fixtures do not travel with the working tree; without them the agreement check uses rendered
# synthetic pairs. Budget: ≈ 6 minutes on an H100 (compiles included).
set -euo pipefail
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
OUT="${OUT:-/tmp/ninet-gpu}"
mkdir -p "$OUT"
{
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  python3 -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)"
  timeout 540 python3 benchmarks/gpu_check.py --out "$OUT/gpu.json"
} 2>&1 | tee "$OUT/gpu.log"
