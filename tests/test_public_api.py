"""The public API: everything in ``lexmpc.__all__`` imports and is documented (Args and Returns where a
function takes or returns something), the subpackages' ``__all__`` names exist, and ``import lexmpc``
is light: no solver is imported until a QP controller is built."""

import enum
import inspect
import subprocess
import sys

import pytest

import lexmpc

SUBPACKAGES = ["lexmpc.model", "lexmpc.tasks", "lexmpc.limits", "lexmpc.qp", "lexmpc.controllers",
               "lexmpc.controllers.mpc", "lexmpc.problem", "lexmpc.cli"]


def _public_callables():
    for name in lexmpc.__all__:
        obj = getattr(lexmpc, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            yield name, obj


def test_every_public_name_imports_and_is_listed():
    assert sorted(lexmpc.__all__) == sorted(lexmpc._EXPORTS)
    assert len(set(lexmpc.__all__)) == len(lexmpc.__all__)
    for name in lexmpc.__all__:
        assert getattr(lexmpc, name) is not None, name
    assert set(lexmpc.__all__) <= set(dir(lexmpc))
    with pytest.raises(AttributeError):
        lexmpc.NoSuchName  # noqa: B018


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_every_name_a_subpackage_exports_exists(package):
    module = __import__(package, fromlist=["__all__"])
    assert module.__doc__
    for name in module.__all__:
        assert getattr(module, name) is not None, f"{package}.{name}"


def _params(fn) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters if p not in ("self", "cls") and not p.startswith("_")]


def test_every_public_class_and_function_is_documented_with_its_arguments():
    missing = []
    for name, obj in _public_callables():
        doc = inspect.getdoc(obj) or ""
        if not doc.strip():
            missing.append(f"{name}: no docstring")
            continue
        if inspect.isclass(obj):
            if issubclass(obj, (BaseException, enum.Enum)):
                continue
            own_init = "__init__" in vars(obj) or any("__init__" in vars(b) for b in obj.__mro__[1:-1]
                                                      if b.__module__.startswith("lexmpc"))
            takes = _params(obj.__init__) if own_init else []
            is_data = hasattr(obj, "__dataclass_fields__")
            if takes and "Args:" not in doc and not (is_data and "Attributes:" in doc):
                missing.append(f"{name}: takes {takes} but its docstring has no Args section")
            for meth_name, meth in vars(obj).items():
                if meth_name.startswith("_") or not inspect.isfunction(meth):
                    continue
                if not (inspect.getdoc(meth) or "").strip():
                    missing.append(f"{name}.{meth_name}: no docstring")
        else:
            takes = _params(obj)
            if takes and "Args:" not in doc:
                missing.append(f"{name}: takes {takes} but its docstring has no Args section")
            returns = inspect.signature(obj).return_annotation
            if returns not in (inspect.Signature.empty, None, "None") and "Returns:" not in doc:
                missing.append(f"{name}: returns {returns} but its docstring has no Returns section")
    assert not missing, "\n".join(missing)


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def test_import_lexmpc_is_light():
    out = _fresh("import sys, lexmpc; from lexmpc.problems.cart_arm import CartArm; arm = CartArm(); "
                 "problem = lexmpc.load_problem('cart-arm'); law = problem.controller('nominal'); "
                 "print(sorted(m for m in ('cvxpy', 'osqp', 'clarabel', 'pinocchio', 'casadi', 'matplotlib') "
                 "if m in sys.modules))")
    assert out == "[]"


def test_a_qp_controller_imports_cvxpy_when_built():
    out = _fresh("import sys, lexmpc; p = lexmpc.load_problem('cart-arm'); p.controller('mpc'); "
                 "print('cvxpy' in sys.modules)")
    assert out == "True"


def test_listing_the_plugins_loads_no_robot_file():
    """Plugin discovery has no side effects: the Panda's URDF is read when it is built, not listed."""
    out = _fresh("import sys, lexmpc; names = sorted(lexmpc.plugins()); "
                 "print(len(names), 'pinocchio' in sys.modules, 'example_robot_data' in sys.modules)")
    assert out == "7 False False"
