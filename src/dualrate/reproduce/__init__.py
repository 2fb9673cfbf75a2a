"""Reproduction of the paper's simulation study: Tables 1-3, Figures 6-9 and 12, a report.

Modules
-------
montecarlo
    :func:`run_seeds` / :func:`run_jobs`: many network realisations on a process pool.
tables
    Table 1 (one realisation and a Monte Carlo band), Tables 2-3 (mismatch), the
    ``H = M + 1`` variant and the ``p x M`` grid.
lissajous
    The 2-D Lissajous tracking of Figure 12.
figures
    Figures 6-9 and 12 as PNG.
report
    ``report.md`` and the terminal tables.
"""
