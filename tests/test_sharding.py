"""The agent axis sharded over devices (nfsac_jax/sharding.py), on 4 CPU devices in a subprocess
(XLA_FLAGS=--xla_force_host_platform_device_count=4 must be set before jax starts): a 4-seed run
interrupted and resumed on 4 devices gives the metrics of the uninterrupted run on one device (to
float rounding: a device vmapping 1 agent rounds a few reductions differently from one vmapping 4),
its checkpoint restores bit for bit and sharded over the 4 devices, and an agent count that does not
divide over them is refused (exit 2, both numbers). Three compiles: slow on a loaded 2-core CPU."""
import json
import os
import subprocess
import sys
import textwrap

from _helpers import metrics_rows, rows_close, subprocess_env

SCRIPT = textwrap.dedent("""
    import json, os, sys
    import jax
    from nfsac_jax.cli import main
    from nfsac_jax.config import resolve
    from nfsac_jax.runner import run

    root = sys.argv[1]
    assert len(jax.devices()) == 4, jax.devices()
    tiny = lambda **kw: resolve("four_goals-sacnf", **{**dict(
        steps=200, eval_every=100, seeds=4, batch_size=16, buffer_size=300, start_steps=20, flows=1,
        hidden=(8,), critic_hidden=(8,), eval_episodes=1, analysis_every=0), **kw})
    from nfsac_jax import checkpoint, sharding

    run(tiny(devices=1, out=os.path.join(root, "one")), progress=False)
    four = os.path.join(root, "four")
    part = run(tiny(steps=100, devices=4, out=four), progress=False)
    layout = sharding.Layout(4)
    restored, _ = checkpoint.restore(os.path.join(four, "checkpoints"), layout.abstract(part.state))
    same = all(bool((a == b).all() | ((a != a) & (b != b)).all())
               for a, b in zip(jax.tree_util.tree_leaves(part.state), jax.tree_util.tree_leaves(restored)))
    spread = {len(x.sharding.device_set) for x in jax.tree_util.tree_leaves(restored)}
    result = run(tiny(out=four), resume=True, progress=False)  # devices None: all 4
    leaf = jax.tree_util.tree_leaves(result.state.params)[0]
    code = main(["train", "--preset", "four_goals-sac", "--steps", "100", "--eval-every", "100",
                 "--seeds", "3", "--quiet", "--out", os.path.join(root, "bad")])
    print(json.dumps({"devices": len(leaf.sharding.device_set), "spec": str(leaf.sharding.spec),
                      "restored_equal": same, "restored_devices": sorted(spread),
                      "bad_code": code, "bad_exists": os.path.exists(os.path.join(root, "bad"))}))
""")


def test_four_devices_equal_one_and_resume_equals_uninterrupted(tmp_path):
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True,
                          env=subprocess_env(devices=4), timeout=2400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["devices"] == 4 and "agents" in info["spec"]
    assert info["restored_equal"] and info["restored_devices"] == [4]  # the resume starts from the same bits
    one, four = metrics_rows(tmp_path / "one"), metrics_rows(tmp_path / "four")
    assert len(one) == len(four) == 8
    assert all(rows_close(a, b) for a, b in zip(four, one)), (four, one)
    assert info["bad_code"] == 2 and not info["bad_exists"]
    line = [x for x in proc.stderr.splitlines() if x.startswith("nfsac: error:")]
    assert len(line) == 1 and "devices:" in line[0] and "3 agents" in line[0] and "4 devices" in line[0], line
