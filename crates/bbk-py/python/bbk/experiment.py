"""Run files for ``bbk-cli experiment --external``: θ's chosen in Python, run as bbk runs its own.

A method that ``bbk-cli experiment`` does not run itself (a peer library such as BoTorch, pycma or
Optuna, ``benches/peers/experiment.py``) is compared with bbk's methods only if run ``r`` of it faces
the start states run ``r`` of bbk's methods face and executes its policies as they do, and its file
is read back only if it has exactly the shape of bbk's. Everything that decides those comes from the
Rust code ``bbk-cli`` itself uses (``bbk_envs::experiment``):

* :func:`run_seed` -- the seed of run ``r`` on a domain, the same for every method;
* :func:`reset_seed` -- the reset seed of episode ``i`` of a run;
* :class:`ThetaRun` -- one run: ``episode(theta)`` runs the domain's policy with ``theta``
  deterministically (the most probable action in every state) from the start state of the next
  episode, within the domain's time limit, as ``random`` and ``cma-es`` run theirs; ``csv()`` is the
  run file, byte for byte as ``bbk-cli experiment`` writes one;
* :func:`format_float` -- a number as bbk's files print it (for the ``.seconds`` files);
* ``DEFAULT_INITIAL_POINTS`` -- the size of bbk's default initial design, which a peer's own initial
  design should match.

>>> import bbk.experiment as ex
>>> run = ex.ThetaRun("mountain-car", ex.run_seed(0, "mountain-car", 0))
>>> episode_return, length, terminated, truncated = run.episode([0.0, 5.0, 0.0])
>>> run.csv().splitlines()[0] == ex.RUN_HEADER + ",theta_0,theta_1,theta_2"
True
"""

from __future__ import annotations

from ._bbk import DEFAULT_INITIAL_POINTS, RUN_HEADER, ThetaRun, format_float
from ._bbk import experiment_reset_seed as reset_seed
from ._bbk import experiment_run_seed as run_seed

__all__ = ["DEFAULT_INITIAL_POINTS", "RUN_HEADER", "ThetaRun", "format_float", "reset_seed", "run_seed"]
