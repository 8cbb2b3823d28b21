# plot.gp: the stability charts, run in results/ with
# -e "lenses='a b ...'; nplans='5x3 11x8'" (the lenses and the noise study's plans).
# LENS.cond.png, select.png, extrapolation.png, smalldata.png, noise.png.
set datafile separator ','
set terminal pngcairo size 1500,480 font ',10'
set grid
set key top left
sel2(a, b) = (strcol(1) eq a && strcol(2) eq b) ? 1 : NaN
# refused (the solver said no): the estimate it would have had, as a cross
ok(c) = strcol(10) eq 'ok' ? c : NaN
no(c) = strcol(10) eq 'refused' ? c : NaN

# ---- 1. condition estimates against degree, problem y (out y and dy)
do for [lens in lenses] {
  f = lens.'.cond.csv'
  set output lens.'.cond.png'
  set multiplot layout 1,3 title lens.': condition estimate of the dense least-squares problem (out y), against degree; crosses: refused by the solver (limit 1e14)'
  set logscale y
  set format y '1e%T'
  set key bottom right
  set xlabel 'total degree'
  set xrange [0.5:16.5]
  py(c) = strcol(4) eq 'y' || strcol(4) eq 'all' ? c : NaN
  do for [ts in 'parity all'] {
    do for [col in '7 8'] {
      if (!(ts eq 'all' && col eq '8')) {
        set title (ts eq 'parity' ? 'symmetry-allowed terms, ' : 'every monomial, ').(col eq '7' ? 'columns normalised (what the solver checks)' : 'columns as they are')
        set ylabel 'condition estimate (1-norm)'
        c = col + 0
        plot 1e14 w l lc rgb 'gray' dt 2 t (col eq '7' ? 'solver limit' : 'solver limit (on the normalised estimate)'), \
          f u 3:(py(ok(column(c)*sel2('raw', ts)))) smooth unique w lp lw 4 pt 7 ps 1.6 t 'raw monomials', \
          f u 3:(py(ok(column(c)*sel2('scaled', ts)))) smooth unique w lp lw 2.5 pt 5 ps 1.3 t 'scaled (half-ranges)', \
          f u 3:(py(ok(column(c)*sel2('mirrored', ts)))) smooth unique w lp pt 9 t 'scaled, mirrored (default)', \
          f u 3:(py(ok(column(c)*sel2('legendre', ts)))) smooth unique w lp pt 11 t 'Legendre, mirrored', \
          f u 3:(py(no(column(c)*sel2('raw', ts)))) w p pt 2 ps 2 lc rgb 'red' t 'refused', \
          f u 3:(py(no(column(c)*sel2('scaled', ts)))) w p pt 2 ps 2 lc rgb 'red' notitle, \
          f u 3:(py(no(column(c)*sel2('mirrored', ts)))) w p pt 2 ps 2 lc rgb 'red' notitle, \
          f u 3:(py(no(column(c)*sel2('legendre', ts)))) w p pt 2 ps 2 lc rgb 'red' notitle
      }
    }
  }
  unset multiplot
}
unset xrange
unset format y

# ---- 2. OLS against OMP: held-out RMS of out x and out y against terms
n = words(lenses)
set terminal pngcairo size 750*(n < 3 ? n : 3),420*((n + 2) / 3) font ',10'
set output 'select.png'
set multiplot layout (n + 2) / 3,(n < 3 ? n : 3) title 'greedy selection: RMS on held-out field heights (solid) and training RMS (dashed) against terms per output'
set xlabel 'terms per output'
set ylabel 'RMS (um)'
set logscale y
set key top right
out(o) = strcol(2) eq o ? 1e3 : NaN
do for [lens in lenses] {
  set title lens
  fo = lens.'.select-ols.csv'
  fm = lens.'.select-omp.csv'
  plot fo u 3:($8*out('x')) w l lw 2 lc 1 t 'OLS out x', fm u 3:($8*out('x')) w l lw 2 lc 2 t 'OMP out x', \
       fo u 3:($8*out('y')) w l lw 2 lc 3 t 'OLS out y', fm u 3:($8*out('y')) w l lw 2 lc 4 t 'OMP out y', \
       fo u 3:($7*out('x')) w l dt 2 lc 1 notitle, fm u 3:($7*out('x')) w l dt 2 lc 2 notitle, \
       fo u 3:($7*out('y')) w l dt 2 lc 3 notitle, fm u 3:($7*out('y')) w l dt 2 lc 4 notitle
}
unset multiplot

# ---- 3. out of domain: fraction of rays outside the fitted box that the
# model passes, and their position error, against S, with and without the
# domain check
set terminal pngcairo size 1500,480*n font ',10'
set output 'extrapolation.png'
set multiplot layout n,2 title 'rays outside the fitted domain (dense degree 8 on the inner 60 % of the field), against the sampled box scale S'
set xlabel 'domain scale S'
set xrange [0.95:2.05]
set key top left
set offsets 0, 0, graph 1.0, 0   # head room for the key
e(l, r, c) = (strcol(1) eq l && strcol(2) eq r && strcol(4) eq c) ? 1 : NaN
do for [lens in lenses] {
  unset logscale y
  set title lens.': fraction of all rays passed outside the domain (lens: black)'
  set ylabel 'fraction of rays'
  plot 'extrapolation.csv' u 3:($14/$5*e(lens, 'minimalellipse', 'on')) w lp lc rgb 'black' lw 2 pt 7 t 'lens passes', \
    for [rp in 'minimalellipse circles nnmask'] 'extrapolation.csv' u 3:($15/$5*e(lens, rp, 'off')) w lp pt 5 t rp.', ray-pass only (pbrt-v4)', \
    for [rp in 'minimalellipse circles nnmask'] 'extrapolation.csv' u 3:($15/$5*e(lens, rp, 'on')) w lp dt 2 pt 9 t rp.', domain check (librtf)'
  set logscale y
  set title lens.': position error of those rays (model and lens both pass, outside the domain)'
  set ylabel 'position RMS (um)'
  plot 1 w l lc rgb 'gray' dt 3 t '1 um', \
       for [rp in 'minimalellipse circles nnmask'] 'extrapolation.csv' u 3:(($16 > 0 ? $17 : NaN)*e(lens, rp, 'off')) w lp pt 5 t rp.' RMS, ray-pass only', \
       for [rp in 'minimalellipse circles nnmask'] 'extrapolation.csv' u 3:(($16 > 0 ? $18 : NaN)*e(lens, rp, 'off')) w lp dt 2 pt 4 t rp.' max'
}
unset multiplot
unset xrange
set offsets 0, 0, 0, 0

# ---- 4. small data and noise
set terminal pngcairo size 750*(n < 3 ? n : 3),420*((n + 2) / 3) font ',10'
set output 'smalldata.png'
set multiplot layout (n + 2) / 3,(n < 3 ? n : 3) title 'held-out position RMS (exact lens, 20,000 rays) against data-set size; crosses at 0.03 um: the fit refused the data set'
set logscale xy
set yrange [0.02:*]
set xlabel 'passing rays in the data set'
set ylabel 'position RMS (um)'
set key top right
s(l, m) = (strcol(1) eq l && strcol(7) eq m) ? 1 : NaN
do for [lens in lenses] {
  set title lens
  plot 'smalldata.csv' u 6:($8*s(lens, 'dense8')) w lp pt 7 t 'dense degree 8', \
       'smalldata.csv' u 6:($8*s(lens, 'ols20')) w lp pt 5 t 'OLS 20 terms (dictionary 15)', \
       'smalldata.csv' u 6:($8*s(lens, 'ols20-deg8')) w lp pt 9 t 'OLS 20 terms (dictionary 8)', \
       'smalldata.csv' u ($6 > 0 ? $6 : 1):(strcol(1) eq lens && strcol(9) ne 'ok' ? 0.03 : NaN) w p pt 2 ps 2 lc rgb 'red' t 'refused'
}
unset multiplot
unset yrange

set output 'noise.png'
set multiplot layout (n + 2) / 3,(n < 3 ? n : 3) title 'held-out position RMS against the exact lens when the data carry Gaussian noise on out x and y'
set xlabel 'noise sigma (um)   (sigma 0 drawn at 0.03)'
set xrange [0.02:*]
nz(x) = x > 0 ? x : 0.03
q(l, p, m) = (strcol(1) eq l && strcol(2) eq p && strcol(5) eq m) ? 1 : NaN
do for [lens in lenses] {
  set title lens
  plot for [p in nplans] for [m in 'dense8 ols20'] 'noise.csv' u (nz($4)):($6*q(lens, p, m)) w lp t m.', '.p.' plan', \
       x w l lc rgb 'gray' dt 2 t 'sigma'
}
unset multiplot
