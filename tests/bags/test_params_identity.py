"""A bag's parameter hash stands for the dynamics: post-processing settings leave it alone."""
from sim_core import load_params

from ros_driveline.bag.simrun import params_sha256


def test_durability_settings_do_not_change_the_parameter_hash():
    p = load_params()
    assert params_sha256(p.replace({"durability.wohler_exponent": 5.0})) == params_sha256(p)
    assert params_sha256(p.replace({"clutch.mu_kinetic": 0.26})) != params_sha256(p)
