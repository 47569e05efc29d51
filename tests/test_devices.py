"""Sharding the batch over several devices changes the results by rounding at most.

The rollout is compiled with reassociation allowed (``CPU_COMPILER_OPTIONS``), so programs
for different device counts may round differently in the last bit; ``fasjax sweep`` runs the
same per-block program on every device and is bit-identical (its own tests check that).
"""

import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent("""
    import sys
    import jax
    import numpy as np
    import fasjax as fj
    n_dev = len(jax.devices())
    rng = np.random.default_rng(0)
    x0s = np.tile([0.0, 1.0, 0.0, 1.0, 0.0, 0.0], (10, 1)) + rng.normal(0, 0.05, (10, 6))
    dist = fj.Sinusoid(amplitude=rng.uniform(0, 0.05, (10, 3)),
                       frequency=rng.uniform(1, 5, (10, 3)), phase=np.zeros((10, 3)),
                       bias=np.zeros((10, 3)))
    out = fj.simulate_batch(fj.paper_setup(), x0s, dist, t_final=0.5, dt=1e-3, block=4)
    np.savez(sys.argv[1], n_dev=n_dev, **out.metrics)
""")


def _run(n_devices: int, path: pathlib.Path) -> dict:
    env = dict(os.environ, JAX_NUM_CPU_DEVICES=str(n_devices), PYTHONPATH=str(ROOT),
               JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", SCRIPT, str(path)], check=True, env=env, cwd=ROOT,
                   timeout=900)
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def test_results_do_not_depend_on_the_number_of_devices(tmp_path):
    one = _run(1, tmp_path / "one.npz")
    three = _run(3, tmp_path / "three.npz")
    assert int(one.pop("n_dev")) == 1 and int(three.pop("n_dev")) == 3
    for k in one:
        if one[k].dtype == bool:
            np.testing.assert_array_equal(one[k], three[k], err_msg=k)
        else:  # float32: a few ulp
            np.testing.assert_allclose(one[k], three[k], rtol=1e-6, atol=1e-12, err_msg=k)
