# plot.gp: the model rtf choose picks for one full-frame sensor against the pixel
# pitch (results/pixels.csv): its cost, and its errors in pixels against the
# tolerance; run in results/.
set datafile separator ','
set terminal pngcairo size 1200,450 font ',10'
set output 'pixels.png'
set multiplot layout 1,2 title 'rtf choose dgauss28deg --sensor-mm 36,24 --pixel-um P --tol-pixels 0.25'
set logscale x 2
set grid
set xlabel 'pixel pitch (um)'
set key top right
set title 'cost of the chosen model'
set ylabel 'operations per ray'
set yrange [0:*]
plot 'pixels.csv' u 4:($6 > 0 ? $6 : NaN) w lp pt 7 lw 2 t 'chosen model'
set title 'its errors (pixels)'
set ylabel 'pixels'
set yrange [0:*]
plot 'pixels.csv' u 4:7 w lp pt 7 t 'position RMS', '' u 4:8 w lp pt 5 t 'worst ESF point shift', \
     0.25 w l dt 2 lc rgb 'black' t 'tolerance'
unset multiplot
