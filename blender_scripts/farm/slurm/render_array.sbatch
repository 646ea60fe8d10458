#!/usr/bin/env bash
# A SLURM array job of a synthetic-face dataset: array task k renders image numbers
# k·CHUNK+1 … (k+1)·CHUNK (Blender starts once per task; finished images are skipped, so a
# requeued task resumes). Submit (docs/synthetic-data.md, "Farms"):
#   COUNT=1000 CHUNK=50
#   jid=$(sbatch --parsable --array=0-$(( (COUNT + CHUNK - 1) / CHUNK - 1 )) \
#         --export=ALL,SDFM_ROOT=$PWD,MODEL=face.sdfm,OUT=/scratch/faces,COUNT=$COUNT,CHUNK=$CHUNK \
#         blender_scripts/farm/slurm/render_array.sbatch)
#   sbatch --dependency=afterok:$jid --export=ALL,SDFM_ROOT=$PWD,OUT=/scratch/faces,FINALIZE=1 \
#         blender_scripts/farm/slurm/render_array.sbatch
# RENDER_ARGS adds render_batch.py flags (default: --vary all --resolution 512).
#SBATCH --job-name=sdfm-faces
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=sdfm-faces-%A_%a.out
set -euo pipefail
PYTHON=${PYTHON:-python}
SCRIPT="$SDFM_ROOT/blender_scripts/render_batch.py"
if [[ -n "${FINALIZE:-}" ]]; then
  exec "$PYTHON" "$SCRIPT" --out "$OUT" --finalize only
fi
k=${SLURM_ARRAY_TASK_ID:?"run as an array job (sbatch --array=…)"}
first=$(( k * CHUNK + 1 ))
last=$(( (k + 1) * CHUNK < COUNT ? (k + 1) * CHUNK : COUNT ))
# shellcheck disable=SC2086  # RENDER_ARGS is a list of flags
exec "$PYTHON" "$SCRIPT" --model "$MODEL" --out "$OUT" --count "$COUNT" --tasks "$first-$last" --finalize no \
  ${RENDER_ARGS:---vary all --resolution 512}
