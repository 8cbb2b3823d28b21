#!/bin/sh
# model-choice/lenses.sh MODE: `rtf choose` on every shipped lens at 2 um pixels,
# each on a sensor its image circle covers, and on dgauss28deg 36 x 24 mm at 1, 2
# and 4 um; tolerance 0.25 px, ESF at 1 m with the film focused there, every
# other option at rtf choose's defaults (full) or on a smaller data set (quick:
# 16 heights x 12 rings, 10,000 held-out rays). results/lenses.csv: what was
# chosen, its cost, its errors and the ESF noise its verdict rested on, or why
# nothing was; the logs in results/lens-LENS-WxH-Pum.{txt,log}.
#
# The sensor: 3:2, centred, its half-diagonal the image height at which the
# exact lens's relative illumination (rtf relillum, film focused at 1 m) has
# fallen to 50 % of its peak, rounded down to two significant digits: the part
# of the image circle that is lit well enough to be used (the geometric circle,
# where the last ray passes, lies beyond it on every shipped lens).
# rtf choose fits and judges only the rays the sensor sends (directions from
# film points within its half-diagonal), and raises the sparse dictionary's
# degree when the models plateau above the tolerance (the chosen model's
# label then says "over degree D").
# Environment: RTF (the rtf binary), WORK (scratch; default ./work).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/model-choice-lenses-$mode
res=$here/results
mkdir -p "$work" "$res"
if [ "$mode" = quick ]; then opts="--heights 16 --rings 12 --eval-rays 10000"; else opts=""; fi
out=$res/lenses.csv
{
  echo "# raytransfer model-choice experiment (lenses), mode $mode: rtf choose LENS --sensor-mm W,H --pixel-um P --tol-pixels 0.25 --distances 1000 $opts"
  echo "# seed 1; sensor 3:2 with its half-diagonal at the image height where the exact lens's relative illumination falls to 50 % (ri50_height_mm; rtf relillum --points 101 --ri-grid 128, film focused at 1 m), two significant digits; result: the chosen model, or none with the best position RMS and ESF shift reached; esf_noise_px: how far the ESF shifts the verdicts rested on move between seeds (common random numbers); seconds: wall clock on a shared machine"
  echo "lens,sensor_w_mm,sensor_h_mm,ri50_height_mm,pixel_um,result,ops_per_ray,position_px,esf_shift_px,esf_noise_px,esf_rays_per_pixel,candidates,seconds"
} >"$out"
# sensor LENS: "W,H RI50" for the lens
sensor() {
  film=$("$rtf" lens info "$1" --json --focus-distance 1000 | sed -n 's/.*"film_distance_mm": *\([0-9.e+-]*\).*/\1/p')
  "$rtf" relillum --lens "$1" --film-distance "$film" --points 101 --ri-grid 128 -o "$work/ri-$1.csv" 2>/dev/null
  awk -F, 'NR > 1 && $1 + 0 == $1 && $2 < 0.5 && !h { h = $1 }
    END { if (!h) exit 1; e = int(log(h) / log(10)); if (h < 1) e--; s = 10 ^ (e - 1); d = int(h / s + 1e-9) * s
          printf "%.4g,%.4g %.4g\n", 2 * d * 3 / sqrt(13), 2 * d * 2 / sqrt(13), h }' "$work/ri-$1.csv"
}
# choose LENS W,H P RI50: one `rtf choose`, one row of CSV
choose() {
  t0=$(date +%s)
  name=lens-$1-$(echo "$2" | tr , x)-$3um
  echo "model-choice (lenses): $1, sensor $2 mm, $3 um pixels ($mode)" >&2
  # shellcheck disable=SC2086
  if "$rtf" choose "$1" --sensor-mm "$2" --pixel-um "$3" --tol-pixels 0.25 --distances 1000 $opts \
      -o "$work/$name.json" >"$work/out.txt" 2>"$work/err.txt"; then
    label=$(sed -n 's/^chose .*(\(.*\)): .*/\1/p' "$work/out.txt" |
      awk -F, '{ if ($1 == "dense") print "dense degree " $2 " / " $4; else print $1 " " $3 " terms" ($2 != 15 ? " over degree " $2 : "") " / " $4 }')
    # --raypass auto: the function it chose
    rp=$(sed -n 's/^rtf choose: ray-pass auto chose \([a-z]*\);.*/\1/p' "$work/out.txt")
    [ -n "$rp" ] && label=$(echo "$label" | sed "s|/ auto$|/ auto: $rp|")
    row=$(grep ' chosen$' "$work/out.txt")
    ops=$(echo "$row" | awk '{print $2}'); lp=$(echo "$row" | awk '{print $3}')
    es=$(echo "$row" | awk '{print $4}'); en=$(echo "$row" | awk '{print $5}')
    rays=$(sed -n 's/^ESF judged at \([0-9]*\) rays per pixel.*/\1/p' "$work/out.txt")
    ncand=$(grep -c -e ' chosen$' -e ' too coarse$' -e ' meets, dearer$' "$work/out.txt")
  elif grep -q 'no model meets' "$work/err.txt"; then
    label="none"; ops=""; en=""; rays=""
    # the best of the runners-up listed on stderr
    lp=$(sed -n 's/^rtf choose:   .*position \([^ ]*\) px, ESF.*/\1/p' "$work/err.txt" | sort -g | head -1)
    es=$(sed -n 's/^rtf choose:   .*ESF shift \([^ ]*\) px$/\1/p' "$work/err.txt" | sort -g | head -1)
    ncand=$(grep -c '^rtf choose:   ' "$work/err.txt")
  else
    cat "$work/err.txt" >&2; exit 1
  fi
  cp "$work/out.txt" "$res/$name.txt"
  grep '^rtf choose: ' "$work/err.txt" | grep -v '^rtf choose:   ' >"$res/$name.stderr.txt" || true
  echo "$1,${2%,*},${2#*,},$4,$3,$label,$ops,$lp,$es,$en,$rays,$ncand,$(( $(date +%s) - t0 ))" >>"$out"
}
start=$(date +%s)
for lens in dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg fisheye10mm phone-asph-test us7535658; do
  s=$(sensor "$lens")
  choose "$lens" "${s% *}" 2 "${s#* }"
done
for p in 1 2 4; do choose dgauss28deg 36,24 "$p" ""; done
echo "total $(( $(date +%s) - start ))" >"$res/lenses-times-$mode.txt"
