"""Studies *about* the method: experiments, setting choices and checks run by hand on finished runs.

The library packages (`ragrasp.gai`, `ragrasp.das`, `ragrasp.stage2`, ...) are the method; the pipeline
(`flows/`, `tasks/`) runs it. What lives here measures or tunes the method and imports the library,
never the other way round (`tests/test_studies.py` checks that no module outside this package imports
it). `ragrasp.bench` stays the benchmarks' room (speed and scaling, not choices). Each module is a
command, ``python -m ragrasp.studies.<name> --help``:

- ``gai_tune``            Stage III retrieval settings on a validation split of training objects, or on a
                          validation run's held-out objects (``--unseen``);
- ``gai_validation_run``  writes a validation-run profile: the parent's training objects only, split again;
- ``gai_origin``          where a finished run's GAI kept grasps came from (retrieved vs random fill);
- ``das_validate``        DAS head-1 variants on a validation split (a finished run, or ``--synthetic``);
- ``das_experiment``      head-1 targets on synthetic ledgers with a known truth (``das_synthetic``);
- ``stage2_held_out``     the one held-out measurement of a head-1 variant chosen on validation;
- ``fingerprint``         content digests of a finished run's artifacts (a refactor leaves them equal).
"""
