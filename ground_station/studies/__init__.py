"""The studies: campaigns of experiments over the fleet, analysed and reported.

* :mod:`~ground_station.studies.leak`: the d4 leakage study and the monitor's detection
  figures (thesis ch. 4.4, Tables 4.5-4.8; `gcs leak-study`);
* :mod:`~ground_station.studies.robustness`: the chapter-5 robustness matrix
  (`gcs robustness`);
* :mod:`~ground_station.studies.multiscale`: the chapter-4 multiscale measures of P1 at
  four leakage levels (Tables 4.2-4.4; `gcs analyze --study`).

Each is split the same way: ``config`` (settings), ``analysis`` (pure maths over
records), ``runner`` (experiments over the link) and ``report`` (JSON, tables, figures).
"""
