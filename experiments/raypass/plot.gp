# plot.gp: the ray-pass functions per lens (results/raypass.csv): pass/fail
# misclassification against the exact lens, and relative-illumination RMSE; run
# in results/.
set datafile separator ','
set terminal pngcairo size 1400,500 font ',10'
set output 'raypass.png'
set multiplot layout 1,2 title 'ray-pass functions per lens (dense polynomial, paper distances)'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set xtics rotate by -30
set key top left
lenses = 'dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg'
# column c of the row for (lens, method), or NaN
# (auto's rows name the function it chose, "auto:radial": matched by prefix)
val(l, m, c) = system(sprintf("grep -v '^#' raypass.csv | awk -F, '$1 == \"%s\" && ($2 == \"%s\" || index($2, \"%s:\") == 1) { print $%d }'", l, m, m, c)) + 0
set print 'raypass.dat'
do for [l in lenses] {
  print sprintf('%s %g %g %g %g %g %g %g %g %g %g', l, val(l, 'minimalellipse', 10), val(l, 'circles', 10), val(l, 'nnmask', 10), \
                val(l, 'radial', 10), val(l, 'auto', 10), \
                val(l, 'minimalellipse', 5), val(l, 'circles', 5), val(l, 'nnmask', 5), val(l, 'radial', 5), val(l, 'auto', 5))
}
unset print
set datafile separator whitespace
set title 'misclassified rays (% of random rays over the fitted domain)'
set ylabel '% misclassified'
set logscale y
plot 'raypass.dat' u 2:xtic(1) t 'minimal ellipses', '' u 3 t 'circles', '' u 4 t 'nearest-neighbour mask', \
     '' u 5 t 'radial', '' u 6 t 'auto', 0.2 w l lw 2 dt 2 t 'target 0.2 %'
set title 'relative-illumination RMSE against the exact lens'
set ylabel 'RMSE'
set yrange [2e-5:*]
plot 'raypass.dat' u 7:xtic(1) t 'minimal ellipses', '' u 8 t 'circles', '' u 9 t 'nearest-neighbour mask', \
     '' u 10 t 'radial', '' u 11 t 'auto', 0.005 w l lw 2 dt 2 t 'target 0.005'
unset multiplot
