# plot.gp: the paper's Figs. 8-11 for the six lenses, from the CSVs run.sh
# wrote; run in results/ with zri set to the Zemax relative-illumination folder.
set datafile separator ','
set datafile missing 'NaN'
set terminal pngcairo size 1500,900 font ',10'
lenses = 'dgauss28deg inversetelephoto petzval cooke40deg tessar wideangle200deg'
zlenses = 'dgauss28deg petzval cooke40deg'  # the lenses with Zemax ESFs
set grid
set key bottom center

set output 'fig8_profiles.png'
set multiplot layout 2,3 title 'Fig. 8: demo scene, middle line (5 rows; mean of R,G,B over the exact maximum): exact lens and RTF models'
set xlabel 'film x (mm)'
set ylabel 'normalised radiance'
do for [lens in lenses] {
  set title lens
  f = lens.'.profile.csv'
  plot f u 1:2 w l lw 2 lc rgb '#1f4fb4' t 'exact lens', f u 1:3 w l lc rgb '#d62728' t 'dense RTF', \
       f u 1:4 w l dt 2 lc rgb '#2ca02c' t 'sparse RTF'
}
unset multiplot

set output 'fig9_relillum.png'
set multiplot layout 2,3 title 'Fig. 9: relative illumination: exact lens, RTF models and Zemax'
set xlabel 'image height (mm)'
set ylabel 'relative illumination'
set key bottom left
set yrange [0:1.05]
do for [lens in lenses] {
  set title lens
  f = lens.'.relillum.csv'
  z = zri.'/'.lens.(lens eq 'wideangle200deg' ? '-circle' : '').'-relativeillum-zemax.csv'
  plot f u 1:2 w l lw 2 lc rgb '#1f4fb4' t 'exact lens', f u 1:3 w l lc rgb '#d62728' t 'dense RTF', \
       f u 1:4 w l dt 2 lc rgb '#2ca02c' t 'sparse RTF', z u 1:2 w l dt 3 lw 2 lc rgb 'black' t 'Zemax'
}
unset multiplot
set yrange [*:*]

set output 'fig10_esf.png'
set multiplot layout 2,3 title 'Fig. 10: on-axis ESF at the two object distances: exact lens, RTF models, Zemax (points)'
set xlabel 'film position (um)'
set ylabel 'ESF'
set key bottom right
do for [lens in lenses] {
  set title lens
  f1 = lens.'.esf1.csv'
  f2 = lens.'.esf2.csv'
  if (strstrt(zlenses, lens) > 0) {
    plot f1 u ($1*1000):2 w l lw 2 lc rgb '#1f4fb4' t 'exact, d1', f1 u ($1*1000):3 w l lc rgb '#d62728' t 'dense, d1', \
         f1 u ($1*1000):4 w l dt 2 lc rgb '#2ca02c' t 'sparse, d1', f1 u ($1*1000):5 every 4 w p pt 6 ps 0.6 lc rgb 'black' t 'Zemax, d1', \
         f2 u ($1*1000):2 w l lw 2 lc rgb '#9467bd' t 'exact, d2', f2 u ($1*1000):3 w l lc rgb '#ff7f0e' t 'dense, d2', \
         f2 u ($1*1000):4 w l dt 2 lc rgb '#8c564b' t 'sparse, d2', f2 u ($1*1000):5 every 4 w p pt 4 ps 0.6 lc rgb 'gray30' t 'Zemax, d2'
  } else {
    plot f1 u ($1*1000):2 w l lw 2 lc rgb '#1f4fb4' t 'exact, d1', f1 u ($1*1000):3 w l lc rgb '#d62728' t 'dense, d1', \
         f1 u ($1*1000):4 w l dt 2 lc rgb '#2ca02c' t 'sparse, d1', \
         f2 u ($1*1000):2 w l lw 2 lc rgb '#9467bd' t 'exact, d2', f2 u ($1*1000):3 w l lc rgb '#ff7f0e' t 'dense, d2', \
         f2 u ($1*1000):4 w l dt 2 lc rgb '#8c564b' t 'sparse, d2'
  }
}
unset multiplot

set output 'fig11_esf_rmse_degree.png'
set multiplot layout 2,3 title 'Fig. 11: ESF RMSE against dense degree (against the exact lens; against Zemax where it has ESFs)'
set xlabel 'dense degree'
set ylabel 'ESF RMSE'
set logscale y
set key top right
sel(l) = (strcol(1) eq l) ? 1 : NaN
do for [lens in lenses] {
  set title lens
  if (strstrt(zlenses, lens) > 0) {
    plot 'degree.csv' u 2:($3*sel(lens)) w lp pt 7 lc rgb '#1f4fb4' t 'vs exact, d1', \
         'degree.csv' u 2:($4*sel(lens)) w lp pt 5 lc rgb '#9467bd' t 'vs exact, d2', \
         'degree.csv' u 2:($5*sel(lens)) w lp pt 6 dt 2 lc rgb 'black' t 'vs Zemax, d1', \
         'degree.csv' u 2:($6*sel(lens)) w lp pt 4 dt 2 lc rgb 'gray30' t 'vs Zemax, d2'
  } else {
    plot 'degree.csv' u 2:($3*sel(lens)) w lp pt 7 lc rgb '#1f4fb4' t 'vs exact, d1', \
         'degree.csv' u 2:($4*sel(lens)) w lp pt 5 lc rgb '#9467bd' t 'vs exact, d2'
  }
}
unset multiplot
