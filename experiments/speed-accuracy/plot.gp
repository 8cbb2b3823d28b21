# plot.gp: output-ray position error (held out) against operations per ray (deterministic
# cost) for the six lenses, dense and sparse; run in results/.
set datafile separator ','
set terminal pngcairo size 1500,900 font ',10'
set output 'all_lenses_ops.png'
set multiplot layout 2,3 title 'output-ray position RMS (held out) against operations per ray: dense vs sparse'
set logscale xy
set grid
set xlabel 'operations per ray'
set ylabel 'position RMS (um)'
set key top right
sel(m) = (strcol(1) eq m) ? 1 : NaN
do for [lens in 'dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg'] {
  set title lens
  f = lens.'.sweep.csv'
  plot f u 5:($6*sel('dense')) w lp pt 7 t 'dense', f u 5:($6*sel('ols')) w lp pt 5 t 'sparse OLS', \
       f u 5:($6*sel('omp')) w lp pt 9 t 'sparse OMP'
}
unset multiplot
