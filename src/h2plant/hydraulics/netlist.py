"""Reading and validating a hydraulic netlist (``model/hydraulics/*.toml``).

A netlist names its component files and wires instances of their components into nodes and
branches::

    [netlist]
    description = "..."
    include = ["components/oil.toml", "components/h2_cylinder.toml", ...]
    fluid = "oil"            # a component of kind "fluid"
    ambient = "ambient"      # a component of kind "ambient"

    [circuit]
    p_static = { value = 20.0, unit = "bar", assumed = "because ..." }   # -> circuit.p_static

    [[cylinders]]            # each creates the volume nodes reb_<name> and comp_<name>
    name = "fl"
    component = "cylinder"

    [[volumes]]              # accumulators and fixed volumes
    name = "acc_a"
    component = "accumulator"

    [[junctions]]            # massless connection points (pressure from the flow constraints)
    name = "a1"

    [[branches]]             # elements in series between two nodes; Q > 0 from -> to
    name = "reb_fl"
    from = "a1"
    to = "reb_fl"
    elements = [{ component = "valve_group", current = "I_valve_1" },
                { component = "chamber_line" }]

    [circuits]               # optional: names for the hydraulically connected sub-circuits
    A = ["reb_fl", ..., "a1", "a2", "acc_a"]

Everything is checked here, before any CasADi is built: unknown or duplicate names, missing
fields, units, ranges, and the topology. A netlist that would need a *virtual volume* (paper
sec. 3.2) is refused with a message naming the node: a junction touching a branch without
inertance (its flow would be algebraic, so the junction pressure would be undefined), junctions
not connected to any volume (their pressure level would be undefined), a junction with fewer
than two branches.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..modeldata import Document, ModelDataError, Section, load_toml, resolve_model_file
from .components import KINDS, Component, Relation
from .fluid import Ambient, Fluid, fluid_ambient_relation
from .resistances import ResistiveComponent
from .volumes import Accumulator, Cylinder, FixedVolume

__all__ = ["Netlist", "CylinderDecl", "VolumeDecl", "ElementDecl", "BranchDecl", "load_netlist",
           "cross_relations", "relations"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
P_STATIC_RANGE = (1e4, 1e8)  # [Pa] plausible absolute static circuit pressures.


@dataclass(frozen=True)
class CylinderDecl:
    name: str
    component: Cylinder
    reb_node: str
    comp_node: str


@dataclass(frozen=True)
class VolumeDecl:
    name: str
    component: Component  # Accumulator or FixedVolume


@dataclass(frozen=True)
class ElementDecl:
    component: ResistiveComponent
    current: str | None


@dataclass(frozen=True)
class BranchDecl:
    name: str
    a: str  # "from" node: Q > 0 leaves it
    c: str  # "to" node: Q > 0 enters it
    elements: tuple[ElementDecl, ...]
    field: str  # dotted path in the netlist, for messages

    @property
    def inertial(self) -> bool:
        return any(e.component.has_inertance for e in self.elements)


@dataclass
class Netlist:
    """A validated netlist (no CasADi built yet)."""

    file: Path
    name: str
    description: str
    fluid: Fluid
    ambient: Ambient
    p_static: float
    p_static_source: str
    cylinders: list[CylinderDecl]
    volumes: list[VolumeDecl]
    junctions: list[str]
    branches: list[BranchDecl]
    circuits: dict[str, list[str]]
    components: dict[str, Component] = field(default_factory=dict)
    node_fields: dict[str, str] = field(default_factory=dict)  # node -> field that defined it

    @property
    def volume_nodes(self) -> list[str]:
        """Volume nodes in state order: rebound chambers, compression chambers, volumes."""
        return ([c.reb_node for c in self.cylinders] + [c.comp_node for c in self.cylinders]
                + [v.name for v in self.volumes])


def load_netlist(name_or_path: str | os.PathLike) -> Netlist:
    """Read a netlist by name (``model/hydraulics/<name>.toml``) or path; see module doc."""
    path = resolve_model_file(name_or_path, "hydraulics")
    doc = load_toml(path)
    head = doc.section("netlist")
    description = head.string("description")
    includes = head.strings("include")
    library = _load_components(head, path, includes)

    fluid = _component(head, "fluid", library, Fluid)
    ambient = _component(head, "ambient", library, Ambient)
    head.finish()

    circ = doc.section("circuit")
    p_static = circ.quantity("p_static", "pressure", minimum=P_STATIC_RANGE[0],
                             maximum=P_STATIC_RANGE[1])
    p_static_source = circ.source or ""
    raw = circ.data["p_static"]
    if isinstance(raw, dict):
        p_static_source = raw.get("source") or ("assumed " + raw["assumed"] if raw.get("assumed")
                                                else p_static_source)
    circ.finish()

    names: dict[str, str] = {}  # node name -> field that defined it

    def claim(node: str, sec: Section, key: str):
        if not _NAME.match(node):
            raise sec.error(key, node, "a name of letters, digits and '_' starting with a letter")
        if node in names:
            raise sec.error(key, node, f"a unique node name (already defined by {names[node]})")
        names[node] = f"{sec.path}.{key}"

    cylinders = []
    for sec in doc.sections("cylinders", default=[]):
        cname = sec.string("name")
        comp = _component(sec, "component", library, Cylinder)
        if any(c.name == cname for c in cylinders):
            raise sec.error("name", cname, "a unique cylinder name")
        decl = CylinderDecl(cname, comp, f"reb_{cname}", f"comp_{cname}")
        claim(decl.reb_node, sec, "name")
        claim(decl.comp_node, sec, "name")
        sec.finish()
        cylinders.append(decl)

    volumes = []
    for sec in doc.sections("volumes", default=[]):
        vname = sec.string("name")
        claim(vname, sec, "name")
        comp = _component(sec, "component", library, (Accumulator, FixedVolume))
        sec.finish()
        volumes.append(VolumeDecl(vname, comp))

    junctions = []
    for sec in doc.sections("junctions", default=[]):
        jname = sec.string("name")
        claim(jname, sec, "name")
        sec.finish()
        junctions.append(jname)

    branches = []
    branch_names: set[str] = set()
    for sec in doc.sections("branches"):
        bname = sec.string("name")
        if not _NAME.match(bname):
            raise sec.error("name", bname,
                            "a name of letters, digits and '_' starting with a letter")
        if bname in branch_names:
            raise sec.error("name", bname, "a unique branch name")
        branch_names.add(bname)
        a, c = sec.string("from"), sec.string("to")
        for key, node in (("from", a), ("to", c)):
            if node not in names:
                raise sec.error(key, node, "a node defined in this netlist (cylinder chambers "
                                "reb_<cyl>/comp_<cyl>, volumes, junctions); known: "
                                + ", ".join(sorted(names)))
        if a == c:
            raise sec.error("to", c, f"a node other than 'from' ({a})")
        elements = []
        el_secs = sec.sections("elements")
        if not el_secs:
            raise sec.error("elements", [], "at least one element")
        for es in el_secs:
            comp = _component(es, "component", library, ResistiveComponent)
            current = es.string("current", default=None)
            if comp.needs_current and current is None:
                raise es.error("current", None,
                               f"the name of the current input driving {comp.kind} '{comp.name}' "
                               "(e.g. \"I_valve_1\")")
            if not comp.needs_current and current is not None:
                raise es.error("current", current, f"no current: a {comp.kind} takes none")
            if current is not None and not _NAME.match(current):
                raise es.error("current", current, "an input name of letters, digits and '_'")
            es.finish()
            elements.append(ElementDecl(comp, current))
        sec.finish()
        branches.append(BranchDecl(bname, a, c, tuple(elements), sec.path))

    circuits_sec = doc.section("circuits") if doc.has("circuits") else None
    doc.finish()

    net = Netlist(path, path.stem, description, fluid, ambient, p_static, p_static_source,
                  cylinders, volumes, junctions, branches, {}, library, dict(names))
    components = _check_topology(net, doc)
    net.circuits = _name_circuits(net, doc, circuits_sec, components)
    _check_cross_relations(net, doc)
    return net


def _load_components(head: Section, netlist_path: Path,
                     includes: list[str]) -> dict[str, Component]:
    """All components of the included files, by name; referencing kinds after the others."""
    pending: list[tuple[str, Section, type[Component]]] = []
    where: dict[str, Path] = {}
    for inc in includes:
        p = (netlist_path.parent / inc).resolve()
        if not p.is_file():
            raise head.error("include", inc,
                             f"an existing component file relative to {netlist_path.parent}")
        cdoc = load_toml(p)
        for key in cdoc.keys():
            sec = cdoc.section(key)
            kind = sec.string("kind", choices=sorted(KINDS))
            if key in where:
                raise sec.error("kind", kind,
                                f"a component name not already defined in {where[key]}")
            where[key] = p
            pending.append((key, sec, KINDS[kind]))
        cdoc.finish()
    library: dict[str, Component] = {}
    # Kinds that refer to other components (valve groups) are built once the others exist.
    for second_pass in (False, True):
        for key, sec, cls in pending:
            if cls.has_references == second_pass:
                library[key] = cls(key, sec, library)
    return library


def _component(sec: Section, key: str, library: dict, cls) -> Component:
    """The component named by field ``key``, which must be an instance of ``cls``."""
    ref = sec.string(key)
    if ref not in library:
        raise sec.error(key, ref, "the name of a component defined in the included files; known: "
                        + ", ".join(sorted(library)))
    comp = library[ref]
    if not isinstance(comp, cls):
        classes = cls if isinstance(cls, tuple) else (cls,)
        if classes == (ResistiveComponent,):
            want = "a resistive kind (" + ", ".join(
                k for k, c in KINDS.items() if issubclass(c, ResistiveComponent)) + ")"
        else:
            want = "kind " + " or ".join(c.kind for c in classes)
        raise sec.error(key, ref, f"a component of {want} (it is a {comp.kind})")
    return comp


def _check_topology(net: Netlist, doc: Document) -> list[set[str]]:
    """Refuse netlists that need a virtual volume; return the connected components."""
    volume_nodes = set(net.volume_nodes)
    junctions = set(net.junctions)
    incident: dict[str, list[BranchDecl]] = {n: [] for n in volume_nodes | junctions}
    for b in net.branches:
        incident[b.a].append(b)
        incident[b.c].append(b)
    for n in net.volume_nodes + net.junctions:
        if not incident[n]:
            raise ModelDataError(net.file, net.node_fields[n], n,
                                 f"a branch connecting node '{n}' (it is connected to nothing)")
    for j in net.junctions:
        if len(incident[j]) < 2:
            raise ModelDataError(net.file, net.node_fields[j], j,
                                 f"a junction joining at least 2 branches (junction '{j}' has "
                                 f"{len(incident[j])}: a dead end needs a volume, not a junction)")
        for b in incident[j]:
            if not b.inertial:
                raise ModelDataError(
                    net.file, f"{b.field}.elements", [e.component.name for e in b.elements],
                    f"a line (inertance) in branch '{b.name}', because it touches junction '{j}': "
                    "a junction pressure follows from the derivative of the flow constraint "
                    "(eq. 26), which needs every branch at the junction to carry a flow state; "
                    "an algebraic branch there would need a virtual volume at "
                    f"'{j}' (or make '{j}' a volume)",
                )
    # Junction clusters (junctions linked directly by branches) must each reach a volume.
    seen: set[str] = set()
    for j in net.junctions:
        if j in seen:
            continue
        cluster, stack, reaches_volume = set(), [j], False
        while stack:
            n = stack.pop()
            if n in cluster:
                continue
            cluster.add(n)
            for b in incident[n]:
                other = b.c if b.a == n else b.a
                if other in junctions:
                    stack.append(other)
                else:
                    reaches_volume = True
        seen |= cluster
        if not reaches_volume:
            names = ", ".join(repr(n) for n in sorted(cluster))
            raise ModelDataError(
                net.file, net.node_fields[sorted(cluster)[0]], sorted(cluster),
                f"junctions connected to at least one volume: junction(s) {names} touch only "
                "other junctions, so their pressure level is undefined without a virtual volume",
            )
    # Connected components of the whole network.
    comps, seen = [], set()
    for n in net.volume_nodes + net.junctions:
        if n in seen:
            continue
        comp, stack = set(), [n]
        while stack:
            m = stack.pop()
            if m in comp:
                continue
            comp.add(m)
            for b in incident[m]:
                stack.append(b.c if b.a == m else b.a)
        seen |= comp
        comps.append(comp)
    return comps


def _name_circuits(net: Netlist, doc: Document, sec: Section | None, comps: list[set[str]]):
    order = net.volume_nodes + net.junctions
    def ordered(s):
        return [n for n in order if n in s]
    if sec is None:
        return {f"circuit_{i + 1}": ordered(c) for i, c in enumerate(comps)}
    out: dict[str, list[str]] = {}
    claimed: set[int] = set()
    for key in sec.keys():
        nodes = sec.strings(key)
        match = [i for i, c in enumerate(comps) if c == set(nodes)]
        if not match:
            hint = [sorted(c) for c in comps if c & set(nodes)]
            raise sec.error(key, nodes, "exactly the nodes of one hydraulically connected "
                            f"sub-circuit; the connected sub-circuits touching these are {hint}")
        if match[0] in claimed:
            raise sec.error(key, nodes, "a sub-circuit not already named")
        claimed.add(match[0])
        out[key] = ordered(comps[match[0]])
    missing = [sorted(c) for i, c in enumerate(comps) if i not in claimed]
    if missing:
        raise ModelDataError(net.file, "circuits", sorted(out),
                             f"a name for every connected sub-circuit; unnamed: {missing}")
    sec.finish()
    return out


def _check_cross_relations(net: Netlist, doc: Document) -> None:
    vals = _values_of(net)
    for rel, comp in cross_relations(net):
        if not rel.violated(vals):
            continue
        field = rel.names[0] if comp is None else f"{comp.path}.{rel.names[0].split('.', 1)[1]}"
        raise ModelDataError(net.file if comp is None else comp.file, field, vals[rel.names[0]],
                             rel.expected(vals))


def _values_of(net: Netlist) -> dict[str, float]:
    vals = {"circuit.p_static": net.p_static}
    for comp in net.components.values():
        vals.update(comp.own_values)
    return vals


def cross_relations(net: Netlist) -> list[tuple[Relation, Component | None]]:
    """Relations between components, on full parameter names, each with the component whose
    file a refusal names (None: the netlist's ``[circuit]``)."""
    p_vap = f"{net.fluid.name}.vapour_pressure"
    out = [(fluid_ambient_relation(net.fluid.name, net.ambient.name), net.fluid),
           (Relation(("circuit.p_static", p_vap), f"circuit.p_static > {p_vap}",
                     lambda p_static, p_vap: p_static > p_vap,
                     "the oil must not boil at rest"), None)]
    for v in net.volumes:
        if isinstance(v.component, Accumulator):
            out += [(rel, v.component)
                    for rel in v.component.circuit_relations("circuit.p_static", p_vap)]
    return out


def relations(net: Netlist) -> list[Relation]:
    """Every parameter relation of the netlist, on full parameter names: each component's own
    (:meth:`Component.relations`) and those between components (:func:`cross_relations`)."""
    own = [rel for comp in net.components.values() for rel in comp.own_relations()]
    return own + [rel for rel, _ in cross_relations(net)]
