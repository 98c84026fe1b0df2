"""One house for the maths: the ROS nodes only wrap the ROS-free components, they never redo a step.

Every ``*_node.py`` of the workspace is parsed (``ast``, nothing is imported, so no rclpy is needed)
and checked against this rule:

  A node converts messages, buffers them by stamp and calls its component's one-step methods. It
  does not reimplement a step, touch a kernel, or compute the initial conditions (``initial.*``
  comes from the parameters, derived once per flight by ``ea_flight.flight_config``).

What is checked, precisely:

1. Kernels stay inside the components. From the modules that define kernels
   (``ea_model.jit.KERNEL_MODULES``: the model maths ``ea_model.integrator/dynamics/jacobians/mixer/
   rotations/state``, ``ea_sim.plant/sensors``, ``ea_estimator.ekf_kernels``,
   ``ea_controller.control_kernels``) a node imports UPPER_CASE layout constants at most, never a
   function; it does not import the simulator's parts (``ea_sim.plant``, ``ea_sim.sensors``) or the
   noise streams (``ea_model.randomness``) at all; and it names nothing ending in ``_kernel`` or
   ``_into``, nor the model functions a step is made of (``propagate``, ``saturate_wrench``,
   ``retract``, ``error_state_jacobians``, ...).
2. Components are built only by their own node, and whole: ``Simulator(`` only in ``ea_sim``'s
   node, ``Estimator(`` / ``make_estimator(`` in ``ea_estimator``'s, ``Controller(`` / ``make_controller(`` in
   ``ea_controller``'s,
   ``SetpointTable(``/``make_reference(`` in ``ea_reference``'s; no node builds a ``Plant(``,
   ``SensorSuite(``, ``NormalBlocks(`` or ``stream(``.
3. The one-step methods (Simulator ``sense/advance/stop_reason``, Estimator ``predict/fuse/
   count_stale/odometry``, Controller ``step/observe``, SetpointTable ``at``) are called only in the
   owning node and only on the component itself (``self.<attr>`` holding it, or a local alias
   ``name = self.<attr>``); the test-only entry points (``step_from_state``, ``update_gyro`` ...
   ``update_velocity``, ``nees``) are called by no node; a specific one-step method name (``sense``,
   ``advance``, ``stop_reason``, ``predict``, ``fuse``, ``count_stale``, ``observe``) is never called on anything
   but the node's own component (the generic names ``step``, ``at``, ``odometry`` are checked only
   where the receiver is a component); and no node assigns into a component's
   state (``self.estimator.x[...] = ...``), except ``Controller.mode`` (settable in flight).
4. No initial conditions in a node: no ``InitialConditions(...)`` built by hand, no
   ``hover_state``/``make_state``/``hover_wrench``/``state13``/``initial_conditions``/``flight_config``,
   no ``'initial.state'``/``'initial.command'`` literals; the three nodes whose component starts from
   x0/u0 (sim, estimator, controller) read it with ``from_params(InitialConditions, ...)``.
5. Only the reference node imports ``ea_reference``.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from ea_model.jit import KERNEL_MODULES

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # ros2_ws/src
NODE_FILES = sorted(p for p in SOURCE_ROOT.glob("*/*/**/*_node.py") if "test" not in p.parts)

OWNER_NODE = {  # component class -> (node file name, one-step methods)
    "Simulator": ("sim_node.py", {"sense", "advance", "stop_reason"}),
    "Estimator": ("estimator_node.py", {"predict", "fuse", "count_stale", "odometry"}),
    "Controller": ("controller_node.py", {"step", "observe"}),
    "SetpointTable": ("reference_node.py", {"at"}),
}
EXTRA_CONSTRUCTORS = {"make_reference": "reference_node.py", "make_estimator": "estimator_node.py",
                      "make_controller": "controller_node.py"}
#: Factories that build a component of the kind (estimator.kind, controller.law): the class they return.
FACTORIES = {"make_estimator": "Estimator", "make_controller": "Controller"}
FORBIDDEN_CONSTRUCTORS = {"Plant", "SensorSuite", "NormalBlocks", "stream"}
FORBIDDEN_MODULES = {"ea_sim.plant", "ea_sim.sensors", "ea_model.randomness"}
STEP_FUNCTIONS = {
    "propagate", "actuator_step", "lag_factor", "saturate_wrench", "state_derivative", "specific_force",
    "acceleration_rows", "error_state_jacobians", "acceleration_input_jacobian", "retract", "difference",
    "transition_matrix", "indi_command", "virtual_input_lqr", "virtual_input_flatness", "awareness_term",
    "correlation_matrix", "reference_from_setpoint",
}
TEST_ONLY_METHODS = {"step_from_state", "update_gyro", "update_accel", "update_attitude", "update_position",
                     "update_velocity", "nees"}
INITIAL_NAMES = {"hover_state", "make_state", "hover_wrench", "state13", "initial_conditions", "flight_config"}
NEEDS_INITIAL = ("sim_node.py", "estimator_node.py", "controller_node.py")
WRITABLE = {("Controller", "mode")}
GENERIC_METHODS = {"step", "at", "odometry"}  # common names: checked only when called on a component


@dataclass
class NodeSource:
    """What the rules look at in one node file."""

    path: Path
    tree: ast.Module
    imports: list[tuple[str, str | None, int]] = field(default_factory=list)  # (module, name or None, line)
    components: dict[str, str] = field(default_factory=dict)  # self attribute -> component class
    aliases: dict[str, str] = field(default_factory=dict)  # local name -> self attribute


def call_name(node: ast.Call) -> str | None:
    """``f`` of ``f(...)`` or ``a.b.f(...)``."""
    if isinstance(node.func, ast.Name):
        return node.func.id
    if isinstance(node.func, ast.Attribute):
        return node.func.attr
    return None


def self_attribute(node: ast.AST) -> str | None:
    """``attr`` if ``node`` is ``self.attr``."""
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self":
        return node.attr
    return None


def parse(path: Path) -> NodeSource:
    tree = ast.parse(path.read_text(), str(path))
    source = NodeSource(path, tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            source.imports.extend((alias.name, None, node.lineno) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            source.imports.extend((node.module, alias.name, node.lineno) for alias in node.names)
        elif isinstance(node, ast.Assign) and len(node.targets) == 1:
            target, value = node.targets[0], node.value
            attribute = self_attribute(target)
            name = call_name(value) if isinstance(value, ast.Call) else None
            if attribute and name is not None and (name in OWNER_NODE or name in FACTORIES):
                source.components[attribute] = FACTORIES.get(name, name)
    for node in ast.walk(tree):  # aliases need the component attributes first
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1):
            continue
        target, value = node.targets[0], node.value
        pairs = (list(zip(target.elts, value.elts, strict=True)) if isinstance(target, ast.Tuple) and isinstance(
            value, ast.Tuple) and len(target.elts) == len(value.elts) else [(target, value)])
        for name, held in pairs:  # name = self.attr, or a, name = x, self.attr
            attribute = self_attribute(held)
            if isinstance(name, ast.Name) and attribute in source.components:
                source.aliases[name.id] = attribute
    return source


def component_of(source: NodeSource, receiver: ast.AST) -> str | None:
    """The component class ``receiver`` holds (``self.attr`` or an alias of it), else None."""
    attribute = self_attribute(receiver)
    if attribute is None and isinstance(receiver, ast.Name):
        attribute = source.aliases.get(receiver.id)
    return source.components.get(attribute) if attribute else None


def node_identifier(node: ast.AST) -> str | None:
    """The name a Name or Attribute node refers to (``f`` of ``f`` or ``a.f``), else None."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def line_of(node: ast.AST) -> int:
    return int(getattr(node, "lineno", 0))


def where(source: NodeSource, line: int) -> str:
    return f"{source.path.relative_to(SOURCE_ROOT)}:{line}"


@pytest.fixture(scope="module", params=NODE_FILES, ids=lambda p: p.name)
def node_source(request: pytest.FixtureRequest) -> NodeSource:
    return parse(request.param)


def test_the_stack_nodes_are_found() -> None:
    names = {p.name for p in NODE_FILES}
    assert {"sim_node.py", "estimator_node.py", "controller_node.py", "reference_node.py"} <= names


def rule_1_no_kernels_or_step_maths(node_source: NodeSource) -> list[str]:
    """Violations of rule 1 (see the module docstring)."""
    violations = []
    for module, name, line in node_source.imports:
        if module in FORBIDDEN_MODULES or (module.startswith(tuple(m + "." for m in FORBIDDEN_MODULES))):
            violations.append(f"{where(node_source, line)}: imports {module}")
        elif (module in KERNEL_MODULES or module.endswith("_kernels")) and (name is None or not name.isupper()):
            violations.append(f"{where(node_source, line)}: imports {name or 'the module'} from kernel module "
                              f"{module} (only UPPER_CASE constants may be imported)")
    for node in ast.walk(node_source.tree):
        identifier = node_identifier(node)
        if identifier and (identifier.endswith(("_kernel", "_into")) or identifier in STEP_FUNCTIONS):
            violations.append(f"{where(node_source, line_of(node))}: uses {identifier}")
    return violations


def rule_2_components_built_by_their_node(node_source: NodeSource) -> list[str]:
    """Violations of rule 2."""
    violations = []
    for node in ast.walk(node_source.tree):
        if not isinstance(node, ast.Call):
            continue
        name = call_name(node)
        owner = OWNER_NODE[name][0] if name in OWNER_NODE else EXTRA_CONSTRUCTORS.get(name or "")
        if name in FORBIDDEN_CONSTRUCTORS:
            violations.append(f"{where(node_source, node.lineno)}: builds {name}(...) (a part of a component)")
        elif owner is not None and node_source.path.name != owner:
            violations.append(f"{where(node_source, node.lineno)}: builds {name}(...), which only {owner} may")
    return violations


def rule_3_one_step_methods_on_the_own_component(node_source: NodeSource) -> list[str]:
    """Violations of rule 3."""
    methods = {method: cls for cls, (_, names) in OWNER_NODE.items() for method in names}
    violations = []
    for node in ast.walk(node_source.tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            method = node.func.attr
            if method in TEST_ONLY_METHODS:
                violations.append(f"{where(node_source, node.lineno)}: calls .{method}() (a test/analysis entry point)")
            elif method in methods:
                held = component_of(node_source, node.func.value)
                if held is None and method not in GENERIC_METHODS:
                    violations.append(f"{where(node_source, node.lineno)}: calls .{method}() on "
                                      f"{ast.unparse(node.func.value)}, not on this node's own component")
        targets: list[ast.AST] = []
        if isinstance(node, ast.Assign):
            targets = list(node.targets)
        elif isinstance(node, ast.AugAssign | ast.AnnAssign):
            targets = [node.target]
        for target in targets:
            chain = target
            while isinstance(chain, ast.Subscript | ast.Attribute):
                inner = chain.value
                held = component_of(node_source, inner)
                if held is not None:
                    attribute = chain.attr if isinstance(chain, ast.Attribute) else None
                    if (held, attribute) not in WRITABLE:
                        violations.append(f"{where(node_source, line_of(node))}: writes into its {held} "
                                          f"({ast.unparse(target)})")
                    break
                chain = inner
    return violations


def rule_4_no_initial_conditions(node_source: NodeSource) -> list[str]:
    """Violations of rule 4."""
    violations = []
    reads_initial = False
    for node in ast.walk(node_source.tree):
        if isinstance(node, ast.Call):
            name = call_name(node)
            if name == "InitialConditions":
                violations.append(f"{where(node_source, node.lineno)}: builds InitialConditions(...) by hand")
            if name == "from_params" and node.args and isinstance(node.args[0], ast.Name) and (
                    node.args[0].id == "InitialConditions"):
                reads_initial = True
        identifier = node_identifier(node)
        if identifier in INITIAL_NAMES:
            violations.append(f"{where(node_source, line_of(node))}: uses {identifier}")
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith(
                ("initial.state", "initial.command")):
            violations.append(f"{where(node_source, line_of(node))}: names the parameter {node.value!r}")
    for _module, name, line in node_source.imports:
        if name in INITIAL_NAMES:
            violations.append(f"{where(node_source, line)}: imports {name}")
    if node_source.path.name in NEEDS_INITIAL and not reads_initial:
        violations.append(f"{node_source.path.name}: does not read from_params(InitialConditions, ...)")
    return violations


def rule_5_only_the_reference_node_imports_ea_reference(node_source: NodeSource) -> list[str]:
    """Violations of rule 5."""
    if node_source.path.name == "reference_node.py":
        return []
    return [f"{where(node_source, line)}: imports {module}" for module, _, line in node_source.imports
            if module == "ea_reference" or module.startswith("ea_reference.")]


Rule = Callable[[NodeSource], list[str]]
RULES: tuple[Rule, ...] = (rule_1_no_kernels_or_step_maths, rule_2_components_built_by_their_node,
         rule_3_one_step_methods_on_the_own_component, rule_4_no_initial_conditions,
         rule_5_only_the_reference_node_imports_ea_reference)


@pytest.mark.parametrize("rule", RULES, ids=lambda r: r.__name__)
def test_nodes_keep_the_rule(node_source: NodeSource, rule: Rule) -> None:
    violations = rule(node_source)
    assert not violations, "\n".join(violations)


def test_rule_3_each_owner_node_drives_its_component() -> None:
    """The positive side: each owner node holds its component and calls its one-step methods on it."""
    for cls, (file_name, methods) in OWNER_NODE.items():
        (path,) = [p for p in NODE_FILES if p.name == file_name]
        source = parse(path)
        assert cls in source.components.values(), f"{file_name} holds no {cls}"
        called = {node.func.attr for node in ast.walk(source.tree) if isinstance(node, ast.Call)
                  and isinstance(node.func, ast.Attribute) and component_of(source, node.func.value) == cls}
        assert called & methods, f"{file_name} never calls {cls}.{'/'.join(sorted(methods))}"



# The rules must be able to fail: each synthetic node below breaks exactly one of them.
BAD_NODES: dict[Rule, tuple[str, str, tuple[str, ...]]] = {
    rule_1_no_kernels_or_step_maths: (
        "estimator_node.py",
        "from ea_model.integrator import propagate\n"
        "from ea_model.state import ODOM_SIZE, state_to_odometry_into\n"
        "from ea_estimator.ekf_kernels import predict_kernel\n",
        ("imports propagate", "state_to_odometry_into", "predict_kernel")),
    rule_2_components_built_by_their_node: (
        "controller_node.py",
        "class N:\n"
        "    def __init__(self):\n"
        "        self.plant = Plant(x0, u0, p, c, dt, seed)\n"
        "        self.estimator = Estimator(dt, p, c)\n",
        ("builds Plant", "builds Estimator")),
    rule_3_one_step_methods_on_the_own_component: (
        "estimator_node.py",
        "class N:\n"
        "    def __init__(self):\n"
        "        self.estimator = Estimator(dt, p, c, initial)\n"
        "    def go(self, other):\n"
        "        other.predict(u)\n"
        "        self.estimator.update_gyro(w, 1e-6)\n"
        "        self.estimator.x[0:3] = 0.0\n"
        "        estimator = self.estimator\n"
        "        estimator.covariance += q\n",
        ("calls .predict() on other", "calls .update_gyro()", "writes into its Estimator (self.estimator.x",
         "writes into its Estimator (estimator.covariance")),
    rule_4_no_initial_conditions: (
        "controller_node.py",
        "from ea_flight.flight_config import initial_conditions\n"
        "x0 = InitialConditions(state=hover_state())\n"
        "flat['initial.command']\n",
        ("imports initial_conditions", "builds InitialConditions", "uses hover_state", "'initial.command'",
         "does not read from_params")),
    rule_5_only_the_reference_node_imports_ea_reference: (
        "sim_node.py", "from ea_reference.reference import make_reference\n", ("imports ea_reference.reference",)),
}


@pytest.mark.parametrize("rule", RULES, ids=lambda r: r.__name__)
def test_each_rule_catches_a_violation(tmp_path: Path, rule: Rule) -> None:
    file_name, text, expected = BAD_NODES[rule]
    package = SOURCE_ROOT / "ea_fake" / "ea_fake"  # only for the relative path in the messages
    path = tmp_path / file_name
    path.write_text(text)
    source = parse(path)
    source.path = package / file_name
    violations = "\n".join(rule(source))
    for needle in expected:
        assert needle in violations, f"{rule.__name__} missed {needle!r}:\n{violations}"
    for other in RULES:  # each example breaks only its rule (rule 4 also misses from_params in the fakes)
        if other is not rule and other is not rule_4_no_initial_conditions:
            assert not other(source), f"{other.__name__} also fired on the {rule.__name__} example"
