"""Training: the layered pipeline of ``ours`` and the learning baselines HRL and CL, every
policy trained by one stage loop (:func:`rl.learn.stage.train_stage`).

Modules, by job: ``config`` (what a run is asked to do), ``validation`` (the fixed validation
scenes and the checkpoint ranking), ``checkpoints`` (files a stage resumes from), ``stop``
(SIGINT / SIGTERM during a run), ``stage`` (one SB3 stage with its callbacks), ``runfiles``
(``train.json``, curves and the resume checks), ``pipeline`` (``ours``: layers 1-2, BP-Net,
layer 3) and ``hrl_cl`` (the learning baselines)."""
