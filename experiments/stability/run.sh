#!/bin/sh
# stability/run.sh MODE: where the fits and the models stop being trustworthy.
# Four studies, each as CSV in results/ (parameters and seeds in # lines) and
# a chart (plot.gp):
#   1. conditioning: `rtf cond` for dense degrees 1-16 with raw monomials, half-
#      range-scaled monomials, scaled on the mirrored symmetric domain (the
#      default fit) and Legendre, on the symmetry-allowed term sets and on every
#      term (LENS.cond.csv);
#   2. OLS against OMP: one `rtf fit --sparse ... --log` per selector, every
#      step's training and held-out-height RMS (LENS.select-METHOD.csv), and the
#      exact-lens error of the final models (select.csv);
#   3. out of domain: dense degree-8 models of the inner 60 % of the field with
#      each ray-pass function, judged by `rtf eval --domain-scale S` with and
#      without the model's domain check (extrapolation.csv);
#   4. small and noisy data: dense degree 8 and sparse OLS fits of shrinking data
#      sets and of data with Gaussian noise on the outputs (`rtf trace
#      --noise-um`), judged against the exact lens (smalldata.csv, noise.csv).
# MODE quick: dgauss28deg and wideangle200deg, smaller data sets; full: the six
# paper lenses. Environment: RTF (the rtf binary), WORK (scratch; default ./work).
set -e
mode=${1:-quick}
here=$(cd "$(dirname "$0")" && pwd)
rtf=${RTF:-rtf}
work=${WORK:-work}/stability-$mode
res=$here/results
mkdir -p "$work" "$res"
rm -f "$res"/*.csv "$res"/*.png
if [ "$mode" = quick ]; then
  lenses="dgauss28deg wideangle200deg"
  fplan="--heights 21 --rings 12"   # fits: 29,505 rays
  budget=40
  nplans="5x3 11x8"                 # noise study: 545 and 7,139 rays
else
  lenses="dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg"
  fplan="--heights 25 --rings 16"   # 61,225 rays
  budget=60
  nplans="5x3 21x12"
fi
# Conditioning depends on where the rays lie, hardly on how many: 7,139 rays
# (dgauss28deg) in both modes; a degree-16 problem on every term then takes
# about a second.
cplan="--heights 11 --rings 8"
# every monomial: degree 16 has 969 terms; quick stops at 14 (680), where all
# the refusals have long begun
[ "$mode" = quick ] && alldeg=1-14 || alldeg=1-16
# BLAS threads only fight the other work on a shared 2-core machine (lsq.h)
OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
export OPENBLAS_NUM_THREADS
sigmas="0 0.3 1 3 10 30"
eseed=1      # rtf eval's seed (random rays over the fitted domain)
nseed=7      # rtf trace --noise-um seed
start=$(date +%s)
# The wide-angle lens's rays end on its front surface, as in the paper (and
# the speed-accuracy experiment): out z and dz are fitted too.
surface() { [ "$1" = wideangle200deg ] && echo "--output-surface front" || true; }
# group FILE SORT-KEYS...: the data rows of a CSV sorted (stably) by the keys,
# so that each curve's rows are contiguous for gnuplot; # lines and header first
group() {
  f=$1; shift
  { grep '^#' "$f"; grep -v '^#' "$f" | head -1; grep -v '^#' "$f" | tail -n +2 | sort -t, -s "$@"; } >"$f.tmp"
  mv "$f.tmp" "$f"
}
hdr() { echo "# raytransfer stability experiment, mode $mode; $*"; }
# evalrow JSON: the columns of an `rtf eval --json` answer used below
evalrow() {
  jq -r '[.rays, .confusion.tp, .confusion.fp, .confusion.fn, .confusion.tn, .refused,
          .outside.rays, .outside.lens_pass, .outside.model_pass, .outside.both_pass,
          .outside.position_um.rms, .outside.position_um.max, .position_um.rms] | map(tostring) | join(",")' "$1"
}

# ---- 1. conditioning
t0=$(date +%s)
for lens in $lenses; do
  echo "stability: conditioning, $lens ($mode)" >&2
  # shellcheck disable=SC2086
  "$rtf" trace "$lens" $cplan $(surface "$lens") -o "$work/$lens.cond.bin"
  out=$res/$lens.cond.csv
  {
    hdr "rtf trace $lens $cplan $(surface "$lens"); rtf cond for each configuration (no random numbers)"
    echo "# raw: inputs as they are, heights y >= 0; scaled: divided by their half-ranges, y >= 0;"
    echo "# mirrored: scaled, with every ray mirrored to (-y, -dx, -dy) (the default fit); legendre: mirrored, Legendre products"
    echo "# terms: parity = the symmetry-allowed sets (x: out x and dx, y: out y and dy; the default), all = every monomial"
    echo "config,termset,degree,problem,terms,rows,cond,cond_unscaled,train_rms_um,status,message"
  } >"$out"
  while read -r config opts; do
    for termset in parity all; do
      extra=""; deg=1-16; [ "$termset" = all ] && extra="--no-parity" && deg=$alldeg
      # shellcheck disable=SC2086
      "$rtf" cond "$work/$lens.cond.bin" --degrees "$deg" $opts $extra >"$work/c.csv"
      grep '^# command' "$work/c.csv" >>"$out"
      # problem by problem (x, then y), each by degree: one line per curve
      grep -v '^#' "$work/c.csv" | tail -n +2 | sort -t, -k2,2 -s | sed "s/^/$config,$termset,/" >>"$out"
    done
  done <<CONFIGS
raw --scale raw --no-mirror
scaled --no-mirror
mirrored
legendre --basis legendre
CONFIGS
done
t_cond=$(( $(date +%s) - t0 ))

# ---- data sets for the fits (exact, and with noise), inner-field sets
t0=$(date +%s)
for lens in $lenses; do
  # shellcheck disable=SC2086
  "$rtf" trace "$lens" $fplan $(surface "$lens") -v -o "$work/$lens.bin" 2>"$work/$lens.trace.log"
done

# ---- 2. OLS against OMP
sel=$res/select.csv
{
  hdr "rtf trace LENS $fplan; rtf fit DATA --sparse METHOD --terms $budget --log (every 5th field height held out of the selection);"
  echo "# rtf eval MODEL --lens LENS --json (20,000 rays, seed $eseed); heldout_*: RMS on the held-out field heights at that many terms, from the log"
  echo "lens,method,terms_x,heldout_x_um_10,heldout_x_um_20,heldout_x_um_40,heldout_y_um_10,heldout_y_um_20,heldout_y_um_40,final_pos_rms_um,cond_max,seconds"
} >"$sel"
for lens in $lenses; do
  for m in ols omp; do
    echo "stability: $m, $lens ($mode)" >&2
    # shellcheck disable=SC2086
    "$rtf" fit "$work/$lens.bin" --sparse "$m" --terms "$budget" --log "$res/$lens.select-$m.csv" \
      -o "$work/$lens.$m.json" 2>"$work/$lens.$m.log" || { tail -3 "$work/$lens.$m.log" >&2; exit 1; }
    "$rtf" eval "$work/$lens.$m.json" --lens "$lens" --json --seed "$eseed" >"$work/e.json"
    grep -v '^#' "$res/$lens.select-$m.csv" | awk -F, -v lens="$lens" -v m="$m" \
      -v pos="$(jq .position_um.rms "$work/e.json")" \
      -v cond="$(jq .raytransfer.fit.cond_max "$work/$lens.$m.json")" \
      -v secs="$(jq .raytransfer.fit.seconds "$work/$lens.$m.json")" \
      -v tx="$(jq .raytransfer.fit.terms.x "$work/$lens.$m.json")" '
      NR > 1 && ($3 == 10 || $3 == 20 || $3 == 40) { v[$2 "," $3] = sprintf("%.4g", 1e3 * $8) }
      END { printf "%s,%s,%s,%s,%s,%s,%s,%s,%s,%.4g,%.3g,%.3g\n", lens, m, tx, v["x,10"], v["x,20"], v["x,40"],
              v["y,10"], v["y,20"], v["y,40"], pos, cond, secs }' >>"$sel"
  done
done
t_sel=$(( $(date +%s) - t0 ))

# ---- 3. out of the fitted domain
t0=$(date +%s)
ext=$res/extrapolation.csv
{
  hdr "rtf trace LENS $fplan --max-height (0.6 x the lens's largest passing height); rtf fit --dense 8 --raypass RP;"
  echo "# rtf eval MODEL --lens LENS --json --domain-scale S [--raypass-only] (20,000 rays, seed $eseed); check: the model's domain check on (librtf) or off (raypass-only, as pbrt-v4's camera)"
  echo "# fractions of all rays judged; outside_*: rays outside the fitted box; outside_pos_*: error of the rays outside the box that model and lens both pass"
  echo "lens,raypass,S,check,rays,lens_pass_frac,model_pass_frac,tp,fp,fn,tn,refused,outside,outside_lens_pass,outside_model_pass,outside_both_pass,outside_pos_rms_um,outside_pos_max_um,pos_rms_um"
} >"$ext"
for lens in $lenses; do
  echo "stability: out of domain, $lens ($mode)" >&2
  hmax=$(sed -n 's/.* heights to \([0-9.e+-]*\) mm.*/\1/p' "$work/$lens.trace.log")
  inner=$(awk -v h="$hmax" 'BEGIN { printf "%.6g", 0.6 * h }')
  # shellcheck disable=SC2086
  "$rtf" trace "$lens" $fplan $(surface "$lens") --max-height "$inner" -o "$work/$lens.inner.bin"
  for rp in minimalellipse circles nnmask; do
    "$rtf" fit "$work/$lens.inner.bin" --dense 8 --raypass "$rp" -o "$work/$lens.inner.$rp.json" 2>"$work/fit.log" ||
      { tail -3 "$work/fit.log" >&2; exit 1; }
    for check in on off; do   # one line per curve: S inside
      for S in 1 1.2 1.5 2; do
        flag=""; [ "$check" = off ] && flag="--raypass-only"
        # shellcheck disable=SC2086
        "$rtf" eval "$work/$lens.inner.$rp.json" --lens "$lens" --json --seed "$eseed" --domain-scale "$S" $flag >"$work/e.json"
        evalrow "$work/e.json" | awk -F, -v OFS=, -v lens="$lens" -v rp="$rp" -v S="$S" -v c="$check" '
          { printf "%s,%s,%s,%s,%s,%.4f,%.4f", lens, rp, S, c, $1, ($2 + $4) / $1, ($2 + $3) / $1
            for (i = 2; i <= 13; i++) printf ",%s", $i; print "" }' >>"$ext"
      done
    done
  done
done
t_ext=$(( $(date +%s) - t0 ))

# ---- 4. small and noisy data
t0=$(date +%s)
small=$res/smalldata.csv
{
  hdr "rtf trace LENS --heights H --rings R --angle-factor A; rtf fit --dense 8 and --sparse ols --terms 20 (dictionary degree 15, and 8);"
  echo "# rtf eval MODEL --lens LENS --json (20,000 rays over the model's fitted domain, seed $eseed); status: ok or the refusal message of rtf fit"
  echo "lens,heights,rings,angle_factor,rays,passing,model,pos_rms_um,status"
} >"$small"
for lens in $lenses; do
  echo "stability: small data, $lens ($mode)" >&2
  while read -r H R A; do
    # shellcheck disable=SC2086
    "$rtf" trace "$lens" --heights "$H" --rings "$R" --angle-factor "$A" $(surface "$lens") -v \
      -o "$work/s.bin" 2>"$work/s.log"
    rays=$(sed -n 's/.*: \([0-9]*\) rays (\([0-9]*\) pass).*/\1,\2/p' "$work/s.log")
    for model in dense8 ols20 ols20-deg8; do
      case $model in
        dense8) opts="--dense 8";;
        ols20) opts="--sparse ols --terms 20";;
        ols20-deg8) opts="--sparse ols --terms 20 --max-degree 8";;
      esac
      # shellcheck disable=SC2086
      if "$rtf" fit "$work/s.bin" $opts -o "$work/s.json" 2>"$work/fit.log"; then
        "$rtf" eval "$work/s.json" --lens "$lens" --json --seed "$eseed" >"$work/e.json"
        pos=$(jq .position_um.rms "$work/e.json"); status=ok
      else
        pos=""; status=$(tail -1 "$work/fit.log" | sed 's/^rtf fit: //; s/,/;/g')
      fi
      echo "$lens,$H,$R,$A,$rays,$model,$pos,$status" >>"$small"
    done
  done <<PLANS
21 12 18
11 8 18
7 5 18
5 3 18
3 2 12
3 1 8
2 1 6
PLANS
done
noise=$res/noise.csv
{
  hdr "rtf trace LENS PLAN --noise-um SIGMA --seed $nseed (Gaussian on out x and y of passing rays); rtf fit --dense 8 / --sparse ols --terms 20;"
  echo "# rtf eval MODEL --lens LENS --json (20,000 rays, seed $eseed): the error against the exact (noise-free) lens"
  echo "lens,plan,rays,sigma_um,model,pos_rms_um,train_rms_x_um"
} >"$noise"
for lens in $lenses; do
  echo "stability: noisy data, $lens ($mode)" >&2
  for plan in $nplans; do
    # shellcheck disable=SC2046
    set -- $(echo "$plan" | tr x ' ')
    for s in $sigmas; do
      # shellcheck disable=SC2086
      "$rtf" trace "$lens" --heights "$1" --rings "$2" $(surface "$lens") --noise-um "$s" --seed "$nseed" -v \
        -o "$work/n.bin" 2>"$work/n.log"
      rays=$(sed -n 's/.*: \([0-9]*\) rays.*/\1/p' "$work/n.log")
      for model in dense8 ols20; do
        [ "$model" = dense8 ] && opts="--dense 8" || opts="--sparse ols --terms 20"
        # shellcheck disable=SC2086
        if "$rtf" fit "$work/n.bin" $opts -o "$work/n.json" 2>"$work/fit.log"; then
          "$rtf" eval "$work/n.json" --lens "$lens" --json --seed "$eseed" >"$work/e.json"
          echo "$lens,$1x$2,$rays,$s,$model,$(jq .position_um.rms "$work/e.json"),$(jq '.raytransfer.fit.train_rms.x * 1000' "$work/n.json")" >>"$noise"
        else
          echo "$lens,$1x$2,$rays,$s,$model,,"  >>"$noise"
        fi
      done
    done
  done
done
group "$small" -k1,1 -k7,7
group "$noise" -k1,1 -k2,2 -k5,5
t_small=$(( $(date +%s) - t0 ))

( cd "$res" && gnuplot -e "lenses='$lenses'; nplans='$nplans'" "$here/plot.gp" )
{
  echo "conditioning $t_cond"
  echo "ols-omp $t_sel"
  echo "extrapolation $t_ext"
  echo "small-noisy $t_small"
  echo "total $(( $(date +%s) - start ))"
} >"$res/times-$mode.txt"
