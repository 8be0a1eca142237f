#!/usr/bin/env bash
# Live use of the real-time tier: feed a clip to flowsr at its frame rate
# (ffmpeg -re), as a camera or a stream would, and report whether flowsr
# keeps up: every frame out, and how far behind the input it finished.
#
#   benches/live.sh CLIP [WIDTHxHEIGHT] [FPS] [FRAMES] [-- flowsr args]
#
# defaults: 640x480, 25 fps, 150 frames, --preset realtime. The clip is
# scaled to the size first (not timed). Needs ffmpeg, ffprobe and a
# release build (cargo build --release). It runs flowsr twice: unpaced
# on the file (its throughput; headroom = throughput / input rate), then
# paced. flowsr never drops a frame: when it is too slow the pipe fills
# and the paced input waits, so a run that keeps up is one with every
# frame out, headroom of at least 1 and the last frame out within a
# second of the input's last.
set -euo pipefail

clip=${1:?usage: benches/live.sh CLIP [WxH] [FPS] [FRAMES] [-- flowsr args]}
size=${2:-640x480}
fps=${3:-25}
frames=${4:-150}
shift $(( $# < 4 ? $# : 4 ))
[[ ${1:-} == -- ]] && shift
args=("$@")
[[ ${#args[@]} -eq 0 ]] && args=(--preset realtime)

root=$(cd "$(dirname "$0")/.." && pwd)
flowsr=${FLOWSR:-$root/target/release/flowsr}
[[ -x $flowsr ]] || { echo "no $flowsr: run cargo build --release first" >&2; exit 1; }
for t in ffmpeg ffprobe; do
  command -v "$t" >/dev/null || { echo "$t is not on PATH" >&2; exit 1; }
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
src=$work/in.y4m
ffmpeg -v error -i "$clip" -vf "scale=${size/x/:},fps=$fps" -frames:v "$frames" \
  -pix_fmt yuv420p -f yuv4mpegpipe "$src"
n=$(ffprobe -v error -count_frames -select_streams v:0 \
  -show_entries stream=nb_read_frames -of csv=p=0 "$src")

# Unpaced first: flowsr's own throughput on this input.
t0=$(date +%s.%N)
"$flowsr" -q "$src" "$work/fast.y4m" "${args[@]}"
t1=$(date +%s.%N)

start=$(date +%s.%N)
ffmpeg -v error -re -i "$src" -f yuv4mpegpipe - |
  "$flowsr" -q - "$work/out.y4m" "${args[@]}"
end=$(date +%s.%N)

out=$(ffprobe -v error -count_frames -select_streams v:0 \
  -show_entries stream=nb_read_frames -of csv=p=0 "$work/out.y4m")
awk -v n="$n" -v out="$out" -v fps="$fps" -v t0="$start" -v t1="$end" \
    -v u0="$t0" -v u1="$t1" -v size="$size" '
BEGIN {
  rate = n / (u1 - u0); took = t1 - t0; paced = n / fps; lag = took - paced
  printf "%s, %d frames: unpaced %.1f fps, headroom %.2fx over %g fps input\n", size, n, rate, rate / fps, fps
  printf "paced: input over %.2f s, flowsr done after %.2f s (%.2f s later), %d of %d frames out\n", paced, took, lag, out, n
  ok = (out == n && rate >= fps && lag <= 1.0)
  printf "%s\n", ok ? "keeps up" : "does not keep up"
  exit (out == n) ? 0 : 1
}'
