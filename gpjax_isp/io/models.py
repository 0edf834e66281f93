"""Saving and loading a fitted GPISP: every array of the model in one ``.npz``, written
atomically, read back bit for bit (so a run resumed from a saved belief continues
exactly as if it had never stopped).

The file holds ``format`` (:data:`FORMAT`), the GPISP's fields by name, the kernel's as
``kernel.<field>`` and, for a shape prior mean, its class as ``prior.class``
(``module:Name``, only classes of the ``gpjax_isp`` package are loaded) and its fields
as ``prior.<field>``. Nothing is pickled.

    save_model("belief.npz", model)
    model = load_model("belief.npz")
"""

from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from gpjax_isp.io.files import atomic_path
from gpjax_isp.kernels import SquaredExponential
from gpjax_isp.model import GPISP

__all__ = ["FORMAT", "load_model", "save_model"]

FORMAT = 1
_CLASS_KEY = "prior.class"


def save_model(path, model: GPISP) -> Path:
    """Writes ``model`` to ``path`` (``.npz``) atomically; returns the path.

    Raises:
        TypeError: if ``model`` is not a GPISP or its prior is not a dataclass.
        ValueError: if the suffix is not ``.npz``.
    """
    path = Path(path)
    if not isinstance(model, GPISP):
        raise TypeError(f"model must be a GPISP, got {type(model).__name__}")
    if path.suffix.lower() != ".npz":
        raise ValueError(f"path must end in .npz, got {str(path)!r}")
    arrays = {"format": np.asarray(FORMAT)}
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
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return path


def _prior_class(name: str):
    module, _, qualname = name.partition(":")
    if not (module == "gpjax_isp" or module.startswith("gpjax_isp.")) or not qualname:
        raise ValueError(f"prior class {name!r} is not a gpjax_isp class")
    return getattr(importlib.import_module(module), qualname)


def load_model(path) -> GPISP:
    """Reads a model written by :func:`save_model`.

    Raises:
        ValueError: for a missing or unreadable file, another format, or missing fields.
    """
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
