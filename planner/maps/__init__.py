"""Cost maps: Gaussian-process models of field measurements and the grids planners read.

Points and values only, nothing of robots or planners: ``gp`` (kernels, exact and lattice GPs, fitting,
prior draws, risk), ``scalable_gp`` (the SKI/Vecchia solver of large surveys), ``lattice_factor`` (the FFT
square-root factor of the lattice SE kernel), ``synthetic`` (synthetic GP-prior surveys), ``costmap`` (the node grid
with its interpolation), ``spec`` and ``source`` (what a scenario asks for and how it is built), ``readers``
(measurement and raster files), ``cache`` (the on-disk map cache) and ``sizes`` (their size estimates).
"""
