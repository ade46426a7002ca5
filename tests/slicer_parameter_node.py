"""The rules of 3D Slicer's ``slicer.parameterNodeWrapper``, re-stated for tests on slicer-core.

Slicer's wrapper needs the Slicer application (Qt); ``slicer-core`` has only
MRML.  This module states, in our own small code, the rules the wrapper applies
(Slicer 5.10, ``Base/Python/slicer/parameterNodeWrapper``) to the field types a
module uses, so a test can build ``SDMParameterNode`` on a real
``vtkMRMLScriptedModuleNode`` and meet the errors Slicer would raise:

* every field is written on construction when the node lacks it (its default
  is written, so a default the field's type refuses raises right there);
* ``int``/``float``/``str``/``bool`` refuse None; ``float`` takes ints; values
  are text parameters (``str(value)``, bools ``"True"``/``"False"``);
* a node class ``T`` accepts None or an instance of ``T`` and defaults to None;
  it is stored as a node reference whose role is the field name (plus an empty
  text parameter of that name marking it present);
* ``Union[A, B, ...]`` stores member ``k`` under ``<name>.<k>``; a value goes to
  the first member whose kind can hold its type and whose checks pass; None
  only fits a ``None`` member, otherwise ``TypeError("Unable to write value
  ...")``; its default is None for ``Optional[X]`` else the first member's;
* ``Annotated[T, WithinRange(lo, hi)]`` / ``Choice([...])`` check on every write;
* reading a field the node lacks writes its default first.
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass

import slicer

NONE_TYPE = type(None)


class Validator:
    """A check run on every write."""

    def validate(self, value) -> None:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class WithinRange(Validator):
    minimum: float
    maximum: float

    def validate(self, value) -> None:
        if not self.minimum <= value <= self.maximum:
            raise ValueError(f"{value} not within [{self.minimum}, {self.maximum}]")


@dataclass
class Choice(Validator):
    choices: list

    def validate(self, value) -> None:
        if value not in self.choices:
            raise ValueError(f"{value!r} not one of {self.choices}")


class _Kind:
    """How one (unannotated) type is checked, stored and read."""

    def __init__(self, type_, validators=()):
        self.type = type_
        self.validators = list(validators)

    def holds(self, value_type) -> bool:
        """Whether this kind is a candidate for values of ``value_type`` (in a union)."""
        return value_type is self.type

    def check(self, value) -> None:
        """Raise TypeError/ValueError where Slicer's validators would."""
        if value is None:
            raise ValueError("Value must not be None")
        if not isinstance(value, (int, float) if self.type is float else self.type):
            raise TypeError(f"{value!r} is not a {self.type.__name__}")
        for validator in self.validators:
            validator.validate(value)

    def default(self):
        return {int: 0, float: 0, str: "", bool: False}[self.type]

    def is_in(self, node, name) -> bool:
        return node.HasParameter(name)

    def write(self, node, name, value) -> None:
        self.check(value)
        node.SetParameter(name, ("True" if value else "False") if self.type is bool
                          else str(value))

    def read(self, node, name):
        text = node.GetParameter(name)
        return text == "True" if self.type is bool else self.type(text)

    def remove(self, node, name) -> None:
        node.UnsetParameter(name)


class _NodeKind(_Kind):
    def holds(self, value_type) -> bool:
        return isinstance(value_type, type) and issubclass(value_type, slicer.vtkMRMLNode)

    def check(self, value) -> None:
        if value is not None and not isinstance(value, self.type):
            raise TypeError(f"{value.GetClassName()} is not a {self.type.__name__}")

    def default(self):
        return None

    def write(self, node, name, value) -> None:
        self.check(value)
        node.SetParameter(name, "")
        node.SetNodeReferenceID(name, value.GetID() if value is not None else None)

    def read(self, node, name):
        return node.GetNodeReference(name)

    def remove(self, node, name) -> None:
        node.UnsetParameter(name)
        node.RemoveNodeReferenceIDs(name)


class _NoneKind(_Kind):
    def check(self, value) -> None:
        if value is not None:
            raise ValueError(f"{value!r} is not None")

    def default(self):
        return None

    def write(self, node, name, value) -> None:
        self.check(value)
        node.SetParameter(name, "True")

    def read(self, node, name):
        return None


class _UnionKind(_Kind):
    def __init__(self, members):
        super().__init__(None)
        self.members = members

    def default(self):
        optional = len(self.members) == 2 and isinstance(self.members[1], _NoneKind)
        return None if optional else self.members[0].default()

    def is_in(self, node, name) -> bool:
        return any(m.is_in(node, f"{name}.{k}") for k, m in enumerate(self.members))

    def _member(self, value) -> int:
        error = None
        for k, member in enumerate(self.members):
            if member.holds(type(value)):
                try:
                    member.check(value)
                    return k
                except (TypeError, ValueError) as e:
                    error = e
        if error is not None:
            raise error
        raise TypeError(f"Unable to write value '{value}' of type {type(value)}")

    def check(self, value) -> None:
        self._member(value)
        for validator in self.validators:
            validator.validate(value)

    def write(self, node, name, value) -> None:
        self.check(value)
        k = self._member(value)
        self.remove(node, name)
        self.members[k].write(node, f"{name}.{k}", value)

    def read(self, node, name):
        for k, member in enumerate(self.members):
            if member.is_in(node, f"{name}.{k}"):
                return member.read(node, f"{name}.{k}")
        raise KeyError(name)

    def remove(self, node, name) -> None:
        for k, member in enumerate(self.members):
            member.remove(node, f"{name}.{k}")


def _kind(type_, validators=()) -> _Kind:
    if typing.get_origin(type_) is typing.Annotated:
        inner, *extras = typing.get_args(type_)
        return _kind(inner, [*validators, *[e for e in extras if isinstance(e, Validator)]])
    if typing.get_origin(type_) in (typing.Union, types.UnionType):
        kind = _UnionKind([_kind(arg) for arg in typing.get_args(type_)])
    elif type_ is NONE_TYPE:
        kind = _NoneKind(type_)
    elif type_ in (int, float, str, bool):
        kind = _Kind(type_)
    elif isinstance(type_, type) and issubclass(type_, slicer.vtkMRMLNode):
        kind = _NodeKind(type_)
    else:
        raise TypeError(f"the parameter node wrapper cannot store {type_!r}")
    kind.validators += list(validators)
    return kind


def parameterNodeWrapper(cls):  # noqa: N802 - Slicer's name
    """Class decorator: typed properties over a ``vtkMRMLScriptedModuleNode``."""
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {}
    for name, hint in hints.items():
        kind = _kind(hint)
        default = getattr(cls, name) if hasattr(cls, name) else kind.default()
        fields[name] = (kind, default)

        def get(self, name=name):
            kind, default = fields[name]
            if not kind.is_in(self.parameterNode, name):
                kind.write(self.parameterNode, name, default)
            return kind.read(self.parameterNode, name)

        def put(self, value, name=name):
            fields[name][0].write(self.parameterNode, name, value)

        setattr(cls, name, property(get, put))

    def init(self, parameterNode):
        self.parameterNode = parameterNode
        for name, (kind, default) in fields.items():
            if not kind.is_in(parameterNode, name):
                kind.write(parameterNode, name, default)

    cls.__init__ = init
    cls.allParameters = fields
    return cls
