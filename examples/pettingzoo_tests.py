"""PettingZoo's own test utilities on flockenv: the parallel API, seeding, max_cycles, the
AEC form's API and rendering.

``flockenv.parallel_env(...)`` is a PettingZoo ``ParallelEnv``; ``flockenv.env(...)`` is its
AEC form (``parallel_to_aec``).  Both take ``max_cycles`` (the episode's length in
decisions, PettingZoo's name for it), so the ``flockenv`` module itself is what
``max_cycles_test`` expects.  ``render_test`` makes the env in each render mode;
``render_mode="human"`` opens a window where there is a display, and on a machine without
one (a server, CI) warns once and draws its frames without showing them.

    python examples/pettingzoo_tests.py
"""

from __future__ import annotations

from pettingzoo.test import (api_test, max_cycles_test, parallel_api_test, parallel_seed_test,
                              render_test)

import flockenv


def main(n_agents: int = 6, max_cycles: int = 50) -> None:
    small = dict(n_agents=n_agents, max_cycles=max_cycles)

    # The parallel API: spaces, reset/step contracts, agents leaving, infos.
    parallel_api_test(flockenv.parallel_env(**small), num_cycles=max_cycles)

    # The same seed flies the same episode (parallel_seed_test takes a constructor).
    parallel_seed_test(lambda: flockenv.parallel_env(**small))

    # max_cycles: calls flockenv.parallel_env(max_cycles=4) and flockenv.env(max_cycles=4).
    max_cycles_test(flockenv)

    # The AEC form, one agent at a time.
    api_test(flockenv.env(**small), num_cycles=max_cycles)

    # Rendering: "rgb_array" frames and "human" (render_test takes a constructor).
    render_test(lambda render_mode=None: flockenv.env(render_mode=render_mode, **small))

    print("PettingZoo's parallel_api_test, parallel_seed_test, max_cycles_test, api_test and "
          "render_test passed")


if __name__ == "__main__":
    main()
