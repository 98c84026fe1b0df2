"""Experiments that fly: sweep planning and runners (local processes or a Dask cluster), the INDI study, the
public code's noise-free flights; their pages come from ea_analysis.
"""
