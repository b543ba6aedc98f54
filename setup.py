# colcon (ament_python) runs setup.py directly; all metadata lives in pyproject.toml.
from setuptools import setup

try:  # colcon-python-setup-py literal_eval()s the distribution: keep python_requires a plain str
    from setuptools.config import _apply_pyprojecttoml as _p

    _p.PYPROJECT_CORRESPONDENCE["requires_python"] = lambda d, v, _r: _p._set_config(d, "python_requires", str(v))
except (ImportError, AttributeError):  # other setuptools layouts: nothing to patch
    pass
setup()
