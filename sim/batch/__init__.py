"""Batches of runs: planning (:mod:`.plan`), the results file (:mod:`.rows`), the engines
(:mod:`.engines`: process pool and Dask), the command line (:mod:`.cli`), the report
(:mod:`.report`), the comparison of two batches (:mod:`.compare`), the ablation
(:mod:`.ablation`), their statistics (:mod:`.stats`) and the engine benchmark (:mod:`.bench`).

The only package of flowtrack that imports ``distributed``, ``tqdm`` and ``matplotlib``.
"""
