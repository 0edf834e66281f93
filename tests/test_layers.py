"""The package layout: imports go one way down the layers, lower layers never load MuJoCo,
the command line's help loads none and prints no warp line, and the installed import names
live under ``gpjax_isp`` (safe beside other distributions' top-level ``kernels``)."""

import ast
import subprocess
import sys
import textwrap
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]

# Layer of each module, by longest matching dotted prefix; a module may import only from
# its own layer or lower ones. The generic solvers sit apart: they import no robot,
# task or geometry code, only the GP layer's validation helpers.
LAYERS = {
    "gpjax_isp.kernels": 0,
    "gpjax_isp": 1,                      # GP model: model, posterior, potentials, shapes, ...
    "gpjax_isp.geometry": 2,
    "gpjax_isp.io": 2,
    "gpjax_isp.io.files": 1,             # the one write helper (stdlib only), also under the GP model's save
    "gpjax_isp.plots": 2,
    "gpjax_isp.robot": 3,
    "gpjax_isp.tasks": 4,
    "gpjax_isp.optimisation": 5,         # gauss_newton, aico and their shared checks
    "gpjax_isp.optimisation.control": 6,
    "gpjax_isp.optimisation.planning": 6,
    "gpjax_isp.optimisation.exploration": 6,
    "gpjax_isp.optimisation.cli": 7,
    "gpjax_isp.optimisation.viewer": 7,
}
SOLVER_MAX_IMPORT = 1
FOLDERS = {"gpjax_isp": ROOT / "gpjax_isp", "gpjax_isp.kernels": ROOT / "kernels",
           "gpjax_isp.optimisation": ROOT / "optimisation"}


def layer_of(module: str) -> int:
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[best]


def project_modules():
    for prefix, folder in FOLDERS.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            yield ".".join([prefix, *parts]), path, path.name == "__init__.py"


def imports_of(path: Path, module: str, is_package: bool):
    """Every project module that ``path`` imports, at any depth of the file."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base]).strip(".")
            names = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in ("gpjax_isp", "kernels", "optimisation"):
                yield node.lineno, name


def is_module(name: str) -> bool:
    return any(name == m for m, _, _ in MODULES)


MODULES = list(project_modules())


def test_every_import_goes_down_the_layers():
    bad = []
    for module, path, is_package in MODULES:
        own = layer_of(module)
        solver = own == LAYERS["gpjax_isp.optimisation"]
        for line, name in imports_of(path, module, is_package):
            if name.split(".")[0] != "gpjax_isp":
                bad.append(f"{path.relative_to(ROOT)}:{line} imports top-level {name}")
                continue
            if not is_module(name):  # `from pkg import Name` of a class or function
                continue
            target = layer_of(name)
            allowed = (target <= SOLVER_MAX_IMPORT or target == own) if solver else target <= own
            if not allowed:
                bad.append(f"{path.relative_to(ROOT)}:{line} ({module}) imports {name}")
    assert not bad, "\n".join(bad)


def test_no_private_name_is_imported_from_another_module():
    bad = []
    for module, path, is_package in MODULES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("gpjax_isp"):
                bad += [f"{path.relative_to(ROOT)}:{node.lineno} {a.name}" for a in node.names
                        if a.name.startswith("_")]
    assert not bad, "\n".join(bad)


def run_python(code: str, *extra_path: Path):
    prefix = "".join(f"import sys; sys.path.insert(0, {str(p)!r})\n" for p in extra_path)
    return subprocess.run([sys.executable, "-c", prefix + textwrap.dedent(code)], capture_output=True,
                          text=True, cwd=ROOT.parent, timeout=300)


LIGHT = ["gpjax_isp", "gpjax_isp.kernels", "gpjax_isp.model", "gpjax_isp.posterior",
         "gpjax_isp.optimisation", "gpjax_isp.optimisation.gauss_newton", "gpjax_isp.optimisation.aico",
         "gpjax_isp.geometry.narrow_band", "gpjax_isp.geometry.measures", "gpjax_isp.geometry.particles",
         "gpjax_isp.io.contacts", "gpjax_isp.io.meshes", "gpjax_isp.plots", "gpjax_isp.optimisation.cli"]


def test_lower_layers_and_the_cli_never_load_mujoco():
    """One process imports the light modules in turn and reports after each what of
    MuJoCo is loaded, so the first module that loads it is named."""
    out = run_python(f"""
        import importlib, sys
        for name in {LIGHT!r}:
            importlib.import_module(name)
            print(name, sorted(m for m in sys.modules if m.split('.')[0] == 'mujoco'))
    """)
    assert out.returncode == 0, out.stderr
    report = out.stdout.strip().splitlines()[-len(LIGHT):]
    assert [line.split(" ", 1)[0] for line in report] == LIGHT
    assert [line for line in report if not line.endswith(" []")] == []


HELP_COMMANDS = [[], ["fit"], ["demo"], ["explore"], ["view"]]


def test_help_loads_no_mujoco_and_prints_no_warp_line():
    """Every command's ``--help`` in one process (each output captured apart): usage
    printed, and neither MuJoCo nor viser loaded, nor a warp line printed, by any."""
    out = run_python(f"""
        import contextlib, io, sys
        from gpjax_isp.optimisation import cli
        for command in {HELP_COMMANDS!r}:
            text = io.StringIO()
            with contextlib.redirect_stdout(text):
                try:
                    cli.main(command + ['--help'])
                except SystemExit:
                    pass
            assert 'usage: gpisp' in text.getvalue(), command
            assert 'warp' not in text.getvalue().lower(), command
            assert not any(m.split('.')[0] == 'mujoco' for m in sys.modules), ('mujoco loaded', command)
            assert not any(m.split('.')[0] == 'viser' for m in sys.modules), ('viser loaded', command)
        print('helps ok')
    """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("helps ok")
    assert "warp" not in (out.stdout + out.stderr).lower()


def test_robot_layer_keeps_the_mjx_warp_probe_off_stdout():
    out = run_python("import gpjax_isp.robot.kinematics")
    assert out.returncode == 0, out.stderr
    assert "warp" not in out.stdout.lower()


def test_imports_beside_another_top_level_kernels_package(tmp_path):
    for name in ("kernels", "optimisation"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("IMPOSTOR = True\n")
    out = run_python("""
        import kernels, optimisation
        assert kernels.IMPOSTOR and optimisation.IMPOSTOR
        import gpjax_isp
        from gpjax_isp.kernels import SquaredExponential
        from gpjax_isp.optimisation import gauss_newton
        import gpjax_isp.kernels as k
        assert not hasattr(k, 'IMPOSTOR') and k.__file__.endswith('kernels/__init__.py')
        print('ok')
    """, tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")
