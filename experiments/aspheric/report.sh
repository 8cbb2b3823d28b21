#!/bin/sh
# aspheric/report.sh: the REPORT.md section of experiments/aspheric from its
# results (in the mode they were made in, results/times.txt); nothing computed.
set -e
here=$(cd "$(dirname "$0")" && pwd)
res=$here/results
lens=phone-asph-test
read -r mode seconds <"$res/$lens.times.txt"
csv2md() {
  grep -v '^#' "$1" | awk -F, 'NR == 1 { h = "|"; s = "|"; for (i = 1; i <= NF; i++) { h = h " " $i " |"; s = s " --- |" }
    print h; print s; next } { r = "|"; for (i = 1; i <= NF; i++) r = r " " $i " |"; print r }'
}
echo "## An aspheric lens (experiments/aspheric)"
echo
echo "\`lenses/$lens\` is raytransfer's own test design, **not a published lens** (lenses/README.md):"
echo "a 4 mm f/2.38 phone-camera-like triplet whose six surfaces are all even aspheres. One \`rtf sweep\`"
echo "($mode mode; command line and seed in the \`#\` lines of \`results/$lens.sweep.csv\`; run time"
echo "$seconds s), objects at 1 m and 3 m, film focused at 1 m. The dashed line"
echo "in the chart is the exact trace's cost per ray, timed in the same process as the models (batched,"
echo "one thread): every aspheric surface costs a Newton iteration per ray, run masked over blocks of"
echo "rays (four to a vector with AVX2 and FMA where the CPU has them)."
echo
echo "![$lens](aspheric/results/$lens.speed_accuracy.png)"
echo
echo "Models (deterministic columns):"
echo
csv2md "$res/$lens.sweep.csv"
echo
echo "Cost per ray, model and exact trace side by side (\`results/$lens.timings.csv\`):"
echo
csv2md "$res/$lens.timings.csv"
echo
grep -v '^#' "$res/$lens.timings.csv" | awk -F, 'NR > 1 { r = $6 / $5; if (n == 0 || r < lo) lo = r; if (r > hi) hi = r; n++ }
  END { printf "The exact trace costs %.0f to %.0f times as much per ray as these models.", lo, hi }'
grep -v '^#' "$res/$lens.sweep.csv" | awk -F, 'NR > 1 && (best == "" || $6 < best) { best = $6; m = $1 " " $2 "/" $3; ops = $5 }
  END { printf " The most accurate, %s (%d operations per ray), leaves %.3g um of output-ray position RMS on held-out rays.\n", m, ops, best }'
echo "Before the batched asphere kernels (which sent aspheric surfaces one ray at a time through the"
echo "scalar step) the same sweep timed the exact trace at 1510 to 2034 ns per ray, 26 to 98 times the models."
echo
echo "\`rtf choose\` on the lens (\`results/$lens.choose.txt\`):"
echo
echo '```'
cat "$res/$lens.choose.txt"
echo '```'
echo
if [ -f "$res/$lens.bench-asphere.txt" ]; then
  echo "The exact trace on this lens against its spherical twin (the same prescription with every conic"
  echo "and aspheric term set to zero: same surface count, radii, spacings and apertures), from"
  echo "\`bench/asphere\` (the scalar trace and the batched trace on both kernels, run side by side in one"
  echo "process, and the batched kernels' agreement with the scalar trace on the same rays):"
  echo
  echo '```'
  cat "$res/$lens.bench-asphere.txt"
  echo '```'
  echo
fi
p=us7535658
if [ -f "$res/$p.pipeline.txt" ]; then
  echo "### A published lens: US Patent 7,535,658 (odd aspheres)"
  echo
  echo "\`lenses/$p\` is the four-element phone lens of US Patent 7,535,658 as transcribed in the ray-optics"
  echo "documentation (provenance, and which numbers are assumptions, in lenses/README.md): eight odd"
  echo "aspheres with r^3 .. r^10 terms, f = 5.555 mm, f/3.5. At the d line its paraxial EFL (5.55507 mm),"
  echo "BFL (0.567838 mm) and f-number (3.50) match the transcription's 5.555, 0.5678 and 3.5, and two"
  echo "real rays of its 0.7071 field land within 1e-5 mm of the transcription's (tests/test_asphere.c)."
  echo "Odd-asphere surfaces have no vector kernel: the batched trace sends them through the one-ray"
  echo "step. The single commands at small sizes (\`results/$p.pipeline.txt\`, made by \`pipeline.sh\`):"
  echo
  echo '```'
  cat "$res/$p.pipeline.txt"
  echo '```'
  echo
  if [ -f "$res/$p.sweep.csv" ] && [ -f "$res/$p.timings.csv" ]; then
    read -r pmode pseconds <"$res/$p.times.txt"
    echo "Its sweep (\`LENSES=$p experiments/aspheric/run.sh $pmode\`, $pseconds s; command line and seed in"
    echo "the \`#\` lines of \`results/$p.sweep.csv\`), objects at 1 m and 3 m. The sweep's ESF rays aim at the"
    echo "part of the rear disc the axial beam uses (\`rtf_esf_aim\`): that beam fills only ~3e-4 of the 3.4 mm"
    echo "disc at a film 0.59 mm behind it. The dashed line is the exact trace's cost per ray, timed beside"
    echo "the models; its odd aspheres go through the one-ray step."
    echo
    echo "![$p](aspheric/results/$p.speed_accuracy.png)"
    echo
    csv2md "$res/$p.sweep.csv"
    echo
    echo "Cost per ray (\`results/$p.timings.csv\`):"
    echo
    csv2md "$res/$p.timings.csv"
    echo
    grep -v '^#' "$res/$p.timings.csv" | awk -F, 'NR > 1 { r = $6 / $5; if (n == 0 || r < lo) lo = r; if (r > hi) hi = r; n++ }
      END { printf "The exact trace costs %.0f to %.0f times as much per ray as these models.", lo, hi }'
    grep -v '^#' "$res/$p.sweep.csv" | awk -F, 'NR > 1 && (best == "" || $6 < best) { best = $6; m = $1 " " $2 "/" $3; ops = $5 }
      END { printf " The most accurate, %s (%d operations per ray), leaves %.3g um of output-ray position RMS on held-out rays.\n", m, ops, best }'
    echo
    if [ -f "$res/$p.choose.txt" ]; then
      echo "\`rtf choose\` on the lens (\`results/$p.choose.txt\`):"
      echo
      echo '```'
      cat "$res/$p.choose.txt"
      echo '```'
      echo
    fi
  else
    echo "No sweep of this lens in this experiment yet (\`LENSES=$p experiments/aspheric/run.sh full\` makes one)."
    echo
  fi
fi
