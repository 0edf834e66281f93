"""Saving and loading a fitted GPISP: every array of the model in one ``.npz``, written
atomically, read back bit for bit (so a run resumed from a saved belief continues
exactly as if it had never stopped).

The file holds ``format`` (:data:`FORMAT`), the GPISP's fields by name, the kernel's as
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

from gpjax_isp.io.files import atomic_path
from gpjax_isp.kernels import SquaredExponential
from gpjax_isp.model import GPISP
from gpjax_isp.runtime import package_version

__all__ = ["FORMAT", "load_model", "read_meta", "save_model"]

FORMAT = 1
_CLASS_KEY = "prior.class"


def _meta(model: GPISP) -> dict:
    prior = None if model.prior is None else f"{type(model.prior).__module__}:{type(model.prior).__qualname__}"
    return {
        "format": FORMAT, "library": "gpjax-isp", "version": package_version(),
        "dim": model.dim, "capacity": model.capacity, "points": int(model.count), "ok": bool(model.ok),
        "dtype": str(model.points.dtype),
        "hyperparameters": {"width": float(model.kernel.width), "prior_variance": float(model.kernel.prior_variance),
                            "bias": float(model.bias), "prior": prior,
                            "default_point_noise": float(model.default_point_noise),
                            "default_normal_noise": float(model.default_normal_noise)},
    }


def _arrays(model: GPISP) -> dict:
    arrays = {"format": np.asarray(FORMAT), "meta": np.asarray(json.dumps(_meta(model)))}
    for f in dataclasses.fields(model):
        value = getattr(model, f.name)
        if f.name == "kernel":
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


def save_model(path, model: GPISP) -> Path:
    """Writes ``model`` to ``path`` (``.npz``) atomically; returns the path.

    Raises:
        TypeError: if ``model`` is not one GPISP (a batched one included) or its prior is
            not a dataclass.
        ValueError: if the suffix is not ``.npz``.
    """
    path = Path(path)
    if not isinstance(model, GPISP):
        raise TypeError(f"model must be a GPISP, got {type(model).__name__}")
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


def load_model(path) -> GPISP:
    """Reads a model written by :func:`save_model`.

    Raises:
        ValueError: for a missing or unreadable file, another format, or missing fields.
    """
    data = _read(path)
    fields = {}
    try:
        for f in dataclasses.fields(GPISP):
            if f.name == "kernel":
                fields["kernel"] = SquaredExponential(**{k.name: jnp.asarray(data[f"kernel.{k.name}"])
                                                         for k in dataclasses.fields(SquaredExponential)})
            elif f.name == "prior":
                if _CLASS_KEY in data:
                    cls = _prior_class(str(data[_CLASS_KEY]))
                    fields["prior"] = cls(**{k.name: jnp.asarray(data[f"prior.{k.name}"])
                                             for k in dataclasses.fields(cls)})
                else:
                    fields["prior"] = None
            else:
                fields[f.name] = jnp.asarray(data[f.name])
    except KeyError as err:
        raise ValueError(f"{path}: the model file lacks {err.args[0]!r}") from None
    return GPISP(**fields)
