# widefield/plot.gp: charts of results/fieldangle.csv and results/ri.csv.
# gnuplot -e "res='results'" plot.gp
if (!exists("res")) res = 'results'
set datafile separator ','
set terminal pngcairo size 1200,1100 font ',10'
set output res.'/fieldangle.png'
f = res.'/fieldangle.csv'
models = 'dense11-cartesian dense11-equal-area ols150-equal-area'
# the equal-area dense model with each ray-pass function (the three above take auto's choice)
rpmodels = 'dense11-equal-area-minimalellipse dense11-equal-area-circles dense11-equal-area-radial dense11-equal-area-nnmask'
lenses = 'wideangle200deg fisheye10mm'
sel(l, m) = sprintf("< grep '^%s,%s,' %s", l, m, f)
set multiplot layout 3,2 title 'Error over field angle (held-out field heights, rays both pass)'
set key top left
set grid
do for [l in lenses] {
  set title l
  set xlabel 'field angle of the chief ray leaving the lens (deg)'
  set ylabel 'position RMS (um)'
  set logscale y
  plot for [m in models] sel(l, m) u 4:($7 > 0 ? $7 : 1/0) w lp pt 7 ps 0.5 t m
}
do for [l in lenses] {
  set title l
  set ylabel 'direction RMS (mrad)'
  plot for [m in models] sel(l, m) u 4:($9 > 0 ? $9 : 1/0) w lp pt 7 ps 0.5 t m, 0.2 w l dt 2 lc rgb 'gray' t 'target 0.2 mrad'
}
unset logscale y
do for [l in lenses] {
  set title l
  set ylabel 'pass/fail disagreement (fraction of rays)'
  plot for [m in rpmodels] sel(l, m) u 4:11 w lp pt 7 ps 0.5 t m[20:]
}
unset multiplot

set terminal pngcairo size 1200,450 font ',10'
set output res.'/ri.png'
g = res.'/ri.csv'
selr(l, m) = sprintf("< grep '^%s,%s,' %s", l, m, g)
set multiplot layout 1,2 title 'Relative illumination: dense 11 equal-area with each ray-pass function against the exact lens'
do for [l in lenses] {
  set title l
  set xlabel 'image height (mm)'
  set ylabel 'relative illumination'
  plot selr(l, 'exact') u 3:4 w l lw 3 lc rgb 'black' t 'exact', \
       for [m in rpmodels] selr(l, m) u 3:4 w l t m[20:]
}
unset multiplot
