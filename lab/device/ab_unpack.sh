#!/usr/bin/env bash
# Unpack one lab/device/ab_chunk.sh call's files (the device tool's files_at folder: <arm>.tar.gz and <arm>.lean.pt
# per arm) into chunk folders, DEST/<arm>/<chunk>/, the layout lab/analysis/ab_compare.py and
# lab/device/land_chunk.sh read:
#   bash lab/device/ab_unpack.sh FILES_AT DEST c1
# Refuses an existing DEST/<arm>/<chunk> (nothing overwritten); an arm without its lean checkpoint (it did not get
# to save) is unpacked and named. Files cut into parts (<file>.part<k>of<n>, above 15 MiB) are joined first; put
# the files of a call and of its follow-up fetch call in one folder.
set -euo pipefail
[ $# -eq 3 ] || { echo "usage: bash lab/device/ab_unpack.sh FILES_AT DEST CHUNK" >&2; exit 2; }
src=$1 dest=$2 chunk=$3
[ -d "$src" ] || { echo "error: $src: no such folder" >&2; exit 2; }
shopt -s nullglob
# files that came back cut (ab_chunk.sh: <file>.part<k>of<n>) are joined in a copy of FILES_AT first; a missing
# part is refused before anything is unpacked
parts=("$src"/*.part1of* "$src"/*/*.part1of*)
if [ ${#parts[@]} -gt 0 ]; then
  stage=$(mktemp -d) && trap 'rm -rf "$stage"' EXIT
  cp -r "$src"/. "$stage"/ && chmod -R u+w "$stage"
  for first in "$stage"/*.part1of* "$stage"/*/*.part1of*; do
    base=${first%.part1of*} n=${first##*.part1of}
    [[ "$n" =~ ^[0-9]+$ ]] || { echo "error: $first: not a part name (<file>.part<k>of<n>)" >&2; exit 2; }
    for k in $(seq 1 "$n"); do
      [ -f "$base.part${k}of$n" ] || { echo "error: $(basename "$base"): part $k of $n missing in $src" >&2; exit 2; }
    done
    for k in $(seq 1 "$n"); do cat "$base.part${k}of$n"; done > "$base" && rm "$base".part*of"$n"
    echo "joined $(basename "$base") from $n parts"
  done
  src=$stage
fi
tars=("$src"/*.tar.gz "$src"/*/*.tar.gz)
[ ${#tars[@]} -gt 0 ] || { echo "error: $src holds no <arm>.tar.gz" >&2; exit 2; }
for t in "${tars[@]}"; do
  d="$dest/$(basename "$t" .tar.gz)/$chunk"
  [ -e "$d" ] && { echo "error: $d exists already" >&2; exit 2; }
done
for t in "${tars[@]}"; do
  arm=$(basename "$t" .tar.gz)
  d="$dest/$arm/$chunk"
  mkdir -p "$d" && tar -xzf "$t" -C "$d"
  lean="$(dirname "$t")/$arm.lean.pt"
  if [ -f "$lean" ]; then cp "$lean" "$d/lean.pt"; elif [ ! -f "$d/lean.pt" ]; then echo "$arm: no lean checkpoint"; fi
  chmod -R u+w "$d"
  echo "$arm -> $d"
done
