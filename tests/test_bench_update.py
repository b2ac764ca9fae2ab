"""`nfsac bench update` at toy size: both policies, both Adam layouts, the compiled kernel counts."""
from nfsac_jax.bench.update import run


def test_bench_update_layouts_and_kernel_counts():
    res = run(["--hidden", "16", "--critic-hidden", "16", "16", "--batch", "32", "--updates", "5",
               "--repeats", "1", "--flows", "2", "--optimizer-layouts", "per_leaf,flat"])
    flat = res["other_layouts"]["flat"]
    assert res["gaussian"]["optimizer_layout"] == "per_leaf" and flat["sac_nf"]["optimizer_layout"] == "flat"
    for r in (res["gaussian"], res["sac_nf"], flat["gaussian"], flat["sac_nf"]):
        assert r["us_per_update"] > 0 and r["fusions_per_update"] > 0
    # flows add kernels; one flat vector per group removes the per-leaf Adam kernels
    assert res["sac_nf"]["fusions_per_update"] > res["gaussian"]["fusions_per_update"]
    assert flat["sac_nf"]["fusions_per_update"] < res["sac_nf"]["fusions_per_update"]
    assert flat["gaussian"]["fusions_per_update"] < res["gaussian"]["fusions_per_update"]
    assert res["ratio_nf_to_gaussian"] == res["sac_nf"]["us_per_update"] / res["gaussian"]["us_per_update"]
