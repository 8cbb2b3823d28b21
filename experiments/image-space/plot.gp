# plot.gp: image-space error against polynomial cost (results/image-space.csv):
# ESF RMSE relative to the ESF's sampling noise, and relative-illumination
# RMSE, per dense degree, with ellipses and with the radial function; run in
# results/.
set datafile separator ','
set terminal pngcairo size 1400,500 font ',10'
set output 'image-space.png'
set multiplot layout 1,2 title 'dgauss28deg: image-space error against the exact lens, dense degrees'
set logscale xy
set grid
set xlabel 'operations per ray'
set key bottom left
set title 'ESF RMSE / sampling noise (1 = the noise)'
plot "< grep -v '^#' image-space.csv | grep ',minimalellipse,'" u 4:6 w lp pt 7 t 'ellipses, 1000 mm', \
     "< grep -v '^#' image-space.csv | grep ',minimalellipse,'" u 4:7 w lp pt 5 t 'ellipses, 1200 mm', \
     "< grep -v '^#' image-space.csv | grep ',radial,'" u 4:6 w lp pt 7 t 'radial, 1000 mm', \
     "< grep -v '^#' image-space.csv | grep ',radial,'" u 4:7 w lp pt 5 t 'radial, 1200 mm', \
     1.2 w l dt 2 lw 2 t 'target 1.2'
set title 'relative-illumination RMSE'
plot "< grep -v '^#' image-space.csv | grep ',minimalellipse,'" u 4:8 w lp pt 7 t 'ellipses', \
     "< grep -v '^#' image-space.csv | grep ',radial,'" u 4:8 w lp pt 7 t 'radial', \
     0.005 w l dt 2 lw 2 t 'target 0.005'
