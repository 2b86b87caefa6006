"""Figures (matplotlib, Agg canvas, no pyplot state): the figure of one plan (``plan.plot_plan``, what
``difftraj demo`` writes) and the drawing helpers the studies share. Imports only ``core``."""
