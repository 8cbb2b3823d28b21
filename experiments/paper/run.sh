#!/bin/sh
# paper/run.sh MODE: the paper's Figs. 8-11 for its six lenses, from the models
# of the speed-accuracy sweeps (WORK/speed-accuracy-MODE/LENS, swept here with
# the same options when missing). Per lens: the dense model nearest degree 8
# (ties: the higher degree) and the sparse model with the lowest held-out
# position RMS. Fig. 8: the middle line of the demo scene rendered through the
# exact lens and both models (a 5-row strip of the film, so that many samples
# per pixel stay cheap; the profile is the mean of its rows); Fig. 9: relative
# illumination against Zemax's; Fig. 10: on-axis ESFs at the paper's distances
# against Zemax's where there are any; Fig. 11: ESF RMSE against dense degree.
# MODE quick: 512 samples per pixel, 2000 ESF rays per pixel; full: 4096 and
# 20,000 (the paper's ESF count).
# The two models are fitted again from the sweep's data set and pupil
# boundary with the sweep job's recipe but the ray-pass function RAYPASS
# (default auto, as rtf fit and rtf choose; "sweep" keeps the sweep's own
# models, minimal ellipses): the polynomials are the sweep's, the ray-pass
# function decides the relative illumination and the profiles' shape (Fig. 8,
# wideangle200deg, full mode: 0.065 RMSE with the sweep's minimal ellipses,
# 0.0069 with auto's radial, against a seed-to-seed noise of 0.0096).
# run.sh MODE LENS...: only those lenses; the other lenses' rows in results/
# are kept as they are.
# Environment: RTF (the rtf binary), WORK (scratch folders; default ./work),
# RAYPASS.
set -e
mode=${1:-quick}
[ $# -gt 0 ] && shift
only="$*"
raypass=${RAYPASS:-auto}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
top=${WORK:-work}
work=$top/paper-$mode
res=$here/results
ref=$here/../../tests/reference
zri=$ref/zemax-relative-illumination
zesf=$ref/zemax-esf
mkdir -p "$work" "$res"
# The speed-accuracy experiment's options for this mode (keep identical, or
# the shared sweep folder refuses the command).
if [ "$mode" = quick ]; then
  sweepopts="--quick --dense 1,3,5,7,9 --sparse ols,omp --terms 10,20,40"
  spp=512; esfrays=2000
else
  sweepopts="--heights 25 --rings 16 --dense 1-16 --sparse ols,omp --terms 10,20,40,80"
  spp=4096; esfrays=20000
fi
seed=1
xres=400; yres=5
start=$(date +%s)
# With a lens list, the rows of the other lenses are carried over from the
# results already there (of this mode only).
old=$work/previous
rm -rf "$old"; mkdir -p "$old"
if [ -n "$only" ]; then
  for f in models profiles relillum esf degree; do
    [ -f "$res/$f.csv" ] || { echo "paper: $res/$f.csv missing: run all lenses first" >&2; exit 1; }
    grep -q "mode $mode:" "$res/$f.csv" || { echo "paper: $res/$f.csv is not of mode $mode" >&2; exit 1; }
    cp "$res/$f.csv" "$old/$f.csv"
  done
  [ -f "$res/times-$mode.txt" ] && cp "$res/times-$mode.txt" "$old/times.txt"
fi
: >"$work/times.txt"

hdr() { # hdr WHAT: the # lines every CSV here starts with
  echo "# raytransfer paper reproduction, mode $mode: $1"
  echo "# models from rtf sweep LENS $sweepopts --distances D1,D2 --film-distance F (wide angle: --output-surface front); seed $seed"
}
rmse() { # rmse FILE COL_A COL_B: RMSE between two columns of a CSV (after its header)
  grep -v '^#' "$1" | awk -F, -v a="$2" -v b="$3" 'NR > 1 && $a != "NaN" && $b != "NaN" { d = $a - $b; s += d * d; n++ }
    END { if (n) printf "%.4g", sqrt(s / n); else printf "" }'
}
data() { grep -v '^#' "$1" | tail -n +2; } # data FILE: a CSV's rows

{
  hdr "the models used per lens (dense: nearest degree 8, ties to the higher; sparse: lowest pos_rms_um; ops and pos_rms_um from the sweep)"
  echo "# raypass: the models' ray-pass function (rtf fit --raypass $raypass on the sweep's rays.bin and rays.bin.boundary, the job's recipe otherwise; auto: its choice)"
  echo "lens,dense_job,dense_degree,dense_ops,dense_pos_rms_um,sparse_job,sparse_method,sparse_terms,sparse_ops,sparse_pos_rms_um,raypass"
} >"$res/models.csv"
{
  hdr "demo-scene middle line (Fig. 8): mean of the rows of a ${xres}x$yres strip, $spp spp; profiles normalised to the exact lens's maximum"
  echo "# noise = exact lens against itself rendered with seed 2"
  echo "lens,film_mm,width_mm,dense_rmse,sparse_rmse,noise_rmse"
} >"$res/profiles.csv"
{
  hdr "relative illumination (Fig. 9), grid 256, film at the exact lens's paraxial focus for infinity (rtf lens info bfl_mm)"
  echo "lens,film_mm,zemax_file,exact_vs_zemax,dense_vs_zemax,sparse_vs_zemax,dense_vs_exact,sparse_vs_exact"
} >"$res/relillum.csv"
{
  hdr "on-axis ESF (Fig. 10), $esfrays rays per pixel, seed $seed; positions from the Zemax file where there is one, else the exact lens's own"
  echo "lens,distance_mm,film_mm,exact_vs_zemax,dense_vs_zemax,sparse_vs_zemax,dense_vs_exact,sparse_vs_exact"
} >"$res/esf.csv"
{
  hdr "ESF RMSE against dense degree (Fig. 11): vs_exact from the sweep (its common-random-number ESFs); vs_zemax by rtf esf, $esfrays rays per pixel"
  echo "lens,degree,vs_exact_1,vs_exact_2,vs_zemax_1,vs_zemax_2"
} >"$res/degree.csv"

while read -r lens d1 d2 film surface; do
  if [ -n "$only" ] && ! echo " $only " | grep -q " $lens "; then
    for f in models profiles relillum esf degree; do grep "^$lens," "$old/$f.csv" >>"$res/$f.csv" || true; done
    [ -f "$old/times.txt" ] && grep "^$lens " "$old/times.txt" >>"$work/times.txt" || true
    continue
  fi
  echo "paper: $lens ($mode)" >&2
  sw=$top/speed-accuracy-$mode/$lens
  if [ ! -f "$sw/sweep.csv" ]; then
    t0=$(date +%s)
    extra=""; [ -n "$surface" ] && extra="--output-surface $surface"
    mkdir -p "$top/speed-accuracy-$mode"
    # shellcheck disable=SC2086
    "$rtf" sweep "$lens" $sweepopts $extra --distances "$d1,$d2" --film-distance "$film" --no-table \
      -o "$sw" 2>"$work/$lens.sweep.log" || { tail -5 "$work/$lens.sweep.log" >&2; exit 1; }
    echo "sweep-$lens $(( $(date +%s) - t0 ))" >>"$work/times.txt"
  fi
  t0=$(date +%s)
  w=$work/$lens
  mkdir -p "$w"
  # Job N of the sweep is row N of sweep.csv and models/NNN.json.
  data "$sw/sweep.csv" | awk -F, -v OFS=, -v lens="$lens" '
    { j = NR - 1
      if ($1 == "dense") { d = $2 - 8; d = d < 0 ? -d : d
        if (dj == "" || d < dd || (d == dd && $2 + 0 > ddeg)) { dj = j; dd = d; ddeg = $2 + 0; dops = $5; dpos = $6 } }
      else if ($6 != "" && (sj == "" || $6 + 0 < spos)) { sj = j; sm = $1; st = $3; sops = $5; spos = $6 + 0 } }
    END { print lens, dj, ddeg, dops, dpos, sj, sm, st, sops, spos }' >"$w/models.txt"
  dense=$sw/models/$(printf %03d "$(cut -d, -f2 "$w/models.txt")").json
  sparse=$sw/models/$(printf %03d "$(cut -d, -f6 "$w/models.txt")").json
  if [ "$raypass" != sweep ]; then
    # The job's recipe (sweep.conf) as rtf fit flags, with this ray-pass
    # function; the output surface is the data set's own.
    for m in dense sparse; do
      j=$(cut -d, -f$([ $m = dense ] && echo 2 || echo 6) "$w/models.txt")
      flags=$(sed -n "s/^job $j: //p" "$sw/sweep.conf" | tr ' ' '\n' | awk -F= -v rp="$raypass" '
        $1 == "raypass" { printf " --raypass %s", rp; next }
        $1 == "output-surface" || $0 == "parity=on" { next }
        $0 == "parity=off" { printf " --no-parity"; next }
        NF == 2 { printf " --%s %s", $1, $2 }')
      # shellcheck disable=SC2086
      "$rtf" fit "$sw/rays.bin" $flags -o "$w/$m.json" 2>"$w/$m.fit.log" || { tail -5 "$w/$m.fit.log" >&2; exit 1; }
    done
    dense=$w/dense.json
    sparse=$w/sparse.json
  fi
  # the ray-pass function the models use (the provenance's; auto records its choice there)
  rp=$(grep -o '"raypass": *"[a-z]*"' "$dense" | head -1 | sed 's/.*"\([a-z]*\)"$/\1/')
  echo "$(cat "$w/models.txt"),$rp" >>"$res/models.csv"

  # Fig. 8: the film just wider (1.1 x) than the exact lens's image circle at
  # this film distance, so that the row shows the circle's edges too.
  "$rtf" relillum --lens "$lens" --film-distance "$film" --points 2 --ri-grid 32 -o "$w/circle.csv" 2>/dev/null
  radius=$(data "$w/circle.csv" | tail -1 | cut -d, -f1)
  width=$(awk -v r="$radius" 'BEGIN { printf "%.6g", 2.2 * r }')
  diag=$(awk -v w="$width" -v x=$xres -v y=$yres 'BEGIN { printf "%.6g", w * sqrt(x * x + y * y) / x }')
  sed -e "s|\"../../lenses/dgauss28deg.json\"|\"$here/../../lenses/dgauss28deg.json\"|" \
      -e "s|\"integer xresolution\" 240 \"integer yresolution\" 160 \"float diagonal\" 43.3|\"integer xresolution\" $xres \"integer yresolution\" $yres \"float diagonal\" $diag|" \
      "$here/../scenes/demo.pbrt" >"$w/strip.pbrt"
  r() { "$rtf" render "$w/strip.pbrt" -o - --spp $spp --film-distance "$film" "$@" 2>>"$w/render.log"; }
  r --camera-lens "$lens" --pfm "$w/exact.pfm"
  r --camera-lens "$lens" --pfm "$w/exact2.pfm" --seed 2
  r --camera-rtf "$dense" --pfm "$w/dense.pfm"
  r --camera-rtf "$sparse" --pfm "$w/sparse.pfm"
  # The profile is the mean over the strip's rows (5 pixels high: a line
  # through the middle of the picture, with five times the samples).
  files=""
  for m in dense sparse exact2; do
    files="$files m=$m"
    k=0
    while [ $k -lt $yres ]; do
      "$rtf" compare "$w/exact.pfm" "$w/$m.pfm" --row $k --csv "$w/$m.$k.prof.csv" >/dev/null
      files="$files $w/$m.$k.prof.csv"
      k=$((k + 1))
    done
  done
  {
    hdr "$lens demo-scene middle line: mean of the $yres rows of a ${xres}x$yres strip, film $film mm, width $width mm, $spp spp; mean of R,G,B over the exact lens's maximum"
    echo "x_mm,exact,dense,sparse,exact_seed2"
    # shellcheck disable=SC2086
    awk -F, -v w="$width" -v n=$xres -v rows=$yres '/^#/ || $1 == "x" { next }
        { i = $1 + 1; v[m, i] += $3 / rows; if (m == "dense") a[i] += $2 / rows; if (i > nx) nx = i }
        END { for (i = 1; i <= nx; i++) if (a[i] > top) top = a[i]
              for (i = 1; i <= nx; i++) printf "%.6g,%.6g,%.6g,%.6g,%.6g\n", ((i - 0.5) / n - 0.5) * w,
                a[i] / top, v["dense", i] / top, v["sparse", i] / top, v["exact2", i] / top }' $files
  } >"$res/$lens.profile.csv"
  p=$res/$lens.profile.csv
  echo "$lens,$film,$width,$(rmse "$p" 2 3),$(rmse "$p" 2 4),$(rmse "$p" 2 5)" >>"$res/profiles.csv"

  # Fig. 9: the Petzval's two Zemax files hold the same curve (the "5 mm
  # input" one belongs to the paper's RTF with 5 mm plane offsets, which do not
  # change the lens's illumination); the one named for the lens alone is used.
  z=$zri/$lens-relativeillum-zemax.csv
  [ "$lens" = wideangle200deg ] && z=$zri/wideangle200deg-circle-relativeillum-zemax.csv
  rifilm=$("$rtf" lens info "$lens" --json 2>/dev/null | sed -n 's/.*"bfl_mm": \([0-9.e+-]*\).*/\1/p')
  # heights out to Zemax's last or the exact lens's image circle, whichever is farther
  "$rtf" relillum --lens "$lens" --film-distance "$rifilm" --points 2 --ri-grid 32 -o "$w/circle.csv" 2>/dev/null
  hmax=$( { tail -1 "$z"; data "$w/circle.csv" | tail -1; } | cut -d, -f1 | sort -g | tail -1)
  for m in exact dense sparse; do
    case $m in exact) src="--lens $lens";; dense) src="--model $dense";; sparse) src="--model $sparse";; esac
    # shellcheck disable=SC2086
    "$rtf" relillum $src --film-distance "$rifilm" --max-height "$hmax" --points 101 --reference "$z" \
      -o "$w/ri-$m.csv" 2>"$w/ri-$m.log"
    sed -n 's/.*RMSE against .*: \([0-9.]*\) .*/\1/p' "$w/ri-$m.log" >"$w/ri-$m.rmse"
  done
  {
    hdr "$lens relative illumination, film $rifilm mm; Zemax: tests/reference/zemax-relative-illumination/$(basename "$z")"
    echo "image_height_mm,exact,dense,sparse"
    paste -d, "$w/ri-exact.csv" "$w/ri-dense.csv" "$w/ri-sparse.csv" | grep -v '^#' | tail -n +2 | cut -d, -f1,2,4,6
  } >"$res/$lens.relillum.csv"
  q=$res/$lens.relillum.csv
  echo "$lens,$rifilm,$(basename "$z"),$(cat "$w/ri-exact.rmse"),$(cat "$w/ri-dense.rmse"),$(cat "$w/ri-sparse.rmse"),$(rmse "$q" 2 3),$(rmse "$q" 2 4)" >>"$res/relillum.csv"

  # Fig. 10 and the Zemax half of Fig. 11.
  k=0
  for d in $d1 $d2; do
    k=$((k + 1))
    ze=$zesf/esf-$lens-c$k.csv
    e() { "$rtf" esf --distances "$d" --film-distance "$film" --rays-per-pixel $esfrays --seed $seed "$@"; }
    if [ -f "$ze" ]; then e --lens "$lens" --positions-from "$ze" -o "$w/esf$k-exact.csv"
    else e --lens "$lens" -o "$w/esf$k-exact.csv"; fi
    e --model "$dense" --positions-from "$w/esf$k-exact.csv" -o "$w/esf$k-dense.csv"
    e --model "$sparse" --positions-from "$w/esf$k-exact.csv" -o "$w/esf$k-sparse.csv"
    if [ -f "$ze" ]; then tail -n +2 "$ze" | cut -d, -f3 >"$w/esf$k-zemax.txt"
    else data "$w/esf$k-exact.csv" | sed 's/.*/NaN/' >"$w/esf$k-zemax.txt"; fi
    {
      hdr "$lens on-axis ESF at $d mm, film $film mm, $esfrays rays per pixel; zemax: $( [ -f "$ze" ] && echo "tests/reference/zemax-esf/$(basename "$ze") (esf_x)" || echo none)"
      echo "position_mm,exact,dense,sparse,zemax"
      data "$w/esf$k-exact.csv" >"$w/a"; data "$w/esf$k-dense.csv" | cut -d, -f2 >"$w/b"
      data "$w/esf$k-sparse.csv" | cut -d, -f2 >"$w/c"
      paste -d, "$w/a" "$w/b" "$w/c" "$w/esf$k-zemax.txt"
    } >"$res/$lens.esf$k.csv"
    f=$res/$lens.esf$k.csv
    echo "$lens,$d,$film,$(rmse "$f" 2 5),$(rmse "$f" 3 5),$(rmse "$f" 4 5),$(rmse "$f" 2 3),$(rmse "$f" 2 4)" >>"$res/esf.csv"
    # every dense model of the sweep against Zemax
    : >"$w/deg$k.txt"
    if [ -f "$ze" ]; then
      data "$sw/sweep.csv" | awk -F, '$1 == "dense" { print NR - 1, $2 }' | while read -r j deg; do
        e --model "$sw/models/$(printf %03d "$j").json" --positions-from "$ze" -o "$w/deg.csv"
        data "$w/deg.csv" | cut -d, -f2 | paste -d, - "$w/esf$k-zemax.txt" |
          awk -F, -v deg="$deg" '{ d = $1 - $2; s += d * d; n++ } END { printf "%s %.4g\n", deg, sqrt(s / n) }' >>"$w/deg$k.txt"
      done
    fi
  done
  data "$sw/sweep.csv" | awk -F, -v OFS=, -v lens="$lens" -v f1="$w/deg1.txt" -v f2="$w/deg2.txt" '
    BEGIN { while ((getline l < f1) > 0) { split(l, a, " "); z1[a[1]] = a[2] }
            while ((getline l < f2) > 0) { split(l, a, " "); z2[a[1]] = a[2] } }
    $1 == "dense" { print lens, $2, $8, $9, ($2 in z1) ? z1[$2] : "NaN", ($2 in z2) ? z2[$2] : "NaN" }' >>"$res/degree.csv"
  echo "$lens $(( $(date +%s) - t0 ))" >>"$work/times.txt"
done <<LENSES
dgauss28deg 1000 1200 67.768
inversetelephoto 3000 40 1.195
petzval 3000 3500 18.667
cooke40deg 300 500 51.915
tessar 1267.384 2000 100
wideangle200deg 3000 100 2.010 front
LENSES

( cd "$res" && gnuplot -e "zri='$zri'" "$here/plot.gp" )
# total: this experiment's own time per lens, summed (without any sweep it had to run)
echo "total $(awk '!/^sweep-/ { s += $2 } END { print s + 0 }' "$work/times.txt")" >>"$work/times.txt"
cp "$work/times.txt" "$res/times-$mode.txt"
