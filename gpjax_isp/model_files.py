"""Saving and loading a fitted GPISP: every array of the model in one ``.npz``, written
atomically, read back bit for bit (so a run resumed from a saved belief continues
exactly as if it had never stopped).

Both solvers' models are saved: a dense :class:`~gpjax_isp.model.GPISP` and a matrix-free
:class:`~gpjax_isp.iterative.IterativeGPISP` (its preconditioner's arrays as
``preconditioner.<field>``, its static config as ``config`` JSON), named by ``model.class``
(a file without it is a dense GPISP). The file holds ``format`` (:data:`FORMAT`), the
model's fields by name, the kernel's as
``kernel.<field>`` and, for a shape prior mean, its class as ``prior.class``
(``module:Name``, only classes of the ``gpjax_isp`` package are loaded) and its fields
as ``prior.<field>``. Nothing is pickled. ``meta`` is a JSON text for people and other
tools: the library version that wrote the file, the dimension, capacity and point count,
the hyperparameters (width, prior variance, constant prior mean or the prior's class,
default noise variances) and whether the fit succeeded; :func:`read_meta` returns it.

    model.save("belief.npz")            # or save_model("belief.npz", model)
    model = GPISP.load("belief.npz")    # or load_model("belief.npz")
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from gpjax_isp import triangular
from gpjax_isp.conjugate_gradients import NystromPreconditioner
from gpjax_isp.io.files import atomic_path
from gpjax_isp.iterative import IterativeConfig, IterativeGPISP
from gpjax_isp.kernels import SquaredExponential
from gpjax_isp.model import GPISP
from gpjax_isp.runtime import package_version

__all__ = ["FORMAT", "MODEL_CLASSES", "load_model", "read_meta", "save_model"]

FORMAT = 1
_CLASS_KEY = "prior.class"
_MODEL_KEY = "model.class"
MODEL_CLASSES = {"GPISP": GPISP, "IterativeGPISP": IterativeGPISP}


def _meta(model) -> dict:
    prior = None if model.prior is None else f"{type(model.prior).__module__}:{type(model.prior).__qualname__}"
    return {
        "format": FORMAT, "library": "gpjax-isp", "version": package_version(), "class": type(model).__name__,
        "dim": model.dim, "capacity": model.capacity, "points": int(model.count), "ok": bool(model.ok),
        "dtype": str(model.points.dtype),
        "hyperparameters": {"width": float(model.kernel.width), "prior_variance": float(model.kernel.prior_variance),
                            "bias": float(model.bias), "prior": prior,
                            "default_point_noise": float(model.default_point_noise),
                            "default_normal_noise": float(model.default_normal_noise)},
    }


def _arrays(model) -> dict:
    arrays = {"format": np.asarray(FORMAT), "meta": np.asarray(json.dumps(_meta(model))),
              _MODEL_KEY: np.asarray(type(model).__name__)}
    for f in dataclasses.fields(model):
        value = getattr(model, f.name)
        if f.name == "config":
            arrays["config"] = np.asarray(json.dumps(dataclasses.asdict(value)))
        elif f.name == "preconditioner":
            arrays.update({f"preconditioner.{k}": np.asarray(v) for k, v in value._asdict().items()})
        elif f.name == "kernel":
            arrays.update({f"kernel.{k.name}": np.asarray(getattr(value, k.name)) for k in dataclasses.fields(value)})
        elif f.name == "prior":
            if value is None:
                continue
            if not dataclasses.is_dataclass(value):
                raise TypeError(f"model.prior must be None or a dataclass, got {type(value).__name__}")
            arrays[_CLASS_KEY] = np.asarray(f"{type(value).__module__}:{type(value).__qualname__}")
            arrays.update({f"prior.{k.name}": np.asarray(getattr(value, k.name)) for k in dataclasses.fields(value)})
        else:
            arrays[f.name] = np.asarray(value)
    return arrays


def save_model(path, model) -> Path:
    """Writes ``model`` (a GPISP or an IterativeGPISP) to ``path`` (``.npz``) atomically;
    returns the path.

    Raises:
        TypeError: if ``model`` is not one model of either solver (a batched one included)
            or its prior is not a dataclass.
        ValueError: if the suffix is not ``.npz``.
    """
    path = Path(path)
    if type(model) not in MODEL_CLASSES.values():
        raise TypeError(f"model must be a GPISP or an IterativeGPISP, got {type(model).__name__}")
    if path.suffix.lower() != ".npz":
        raise ValueError(f"path must end in .npz, got {str(path)!r}")
    if model.points.ndim != 2:
        raise TypeError(f"model must be one GPISP, got a batch of shape {model.points.shape[:-2]}")
    arrays = _arrays(model)  # every check before the file is opened
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return path


def _prior_class(name: str):
    module, _, qualname = name.partition(":")
    if not (module == "gpjax_isp" or module.startswith("gpjax_isp.")) or not qualname:
        raise ValueError(f"prior class {name!r} is not a gpjax_isp class")
    return getattr(importlib.import_module(module), qualname)


def _read(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except Exception as err:  # zipfile.BadZipFile, OSError, ValueError, ...
        raise ValueError(f"{path}: not a readable model file ({type(err).__name__}: {err})") from None
    if int(data.get("format", -1)) != FORMAT:
        raise ValueError(f"{path}: model format {data.get('format')!r}, expected {FORMAT}")
    return data


def read_meta(path) -> dict:
    """The ``meta`` JSON of a model file (module docstring), without building the model.

    Raises:
        ValueError: as :func:`load_model`, or for a file without ``meta``.
    """
    data = _read(path)
    if "meta" not in data:
        raise ValueError(f"{path}: the model file has no meta (written before it existed)")
    return json.loads(str(data["meta"]))


def load_model(path):
    """Reads a model written by :func:`save_model` (a GPISP or an IterativeGPISP).

    Raises:
        ValueError: for a missing or unreadable file, another format, an unknown model
            class, or missing fields.
    """
    data = _read(path)
    name = str(data.get(_MODEL_KEY, "GPISP"))
    if name not in MODEL_CLASSES:
        raise ValueError(f"{path}: unknown model class {name!r}, expected one of {sorted(MODEL_CLASSES)}")
    cls = MODEL_CLASSES[name]
    fields = {}
    try:
        for f in dataclasses.fields(cls):
            if f.name == "config":
                fields["config"] = IterativeConfig(**json.loads(str(data["config"])))
            elif f.name == "preconditioner":
                fields["preconditioner"] = NystromPreconditioner(
                    **{k: jnp.asarray(data[f"preconditioner.{k}"]) for k in NystromPreconditioner._fields})
            elif f.name == "kernel":
                fields["kernel"] = SquaredExponential(**{k.name: jnp.asarray(data[f"kernel.{k.name}"])
                                                         for k in dataclasses.fields(SquaredExponential)})
            elif f.name == "prior":
                if _CLASS_KEY in data:
                    prior_cls = _prior_class(str(data[_CLASS_KEY]))
                    fields["prior"] = prior_cls(**{k.name: jnp.asarray(data[f"prior.{k.name}"])
                                                   for k in dataclasses.fields(prior_cls)})
                else:
                    fields["prior"] = None
            elif f.name == "block_inverses" and f.name not in data:  # written before the field existed
                fields[f.name] = triangular.diagonal_inverses(fields["cholesky"])
            else:
                fields[f.name] = jnp.asarray(data[f.name])
    except KeyError as err:
        raise ValueError(f"{path}: the model file lacks {err.args[0]!r}") from None
    return cls(**fields)
