"""Jobs: run one experiment into one results directory, sweeps of them, on local or Ray
workers.  No flags here (that is :mod:`hybridpg_mj.cli`); progress and recording are
callbacks handed in."""
