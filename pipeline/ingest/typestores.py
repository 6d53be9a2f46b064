"""The typestores that decode a recording's messages (see :mod:`pipeline.ingest.bags`).

Definitions come from the bag itself (ROS 1 connection headers, MCAP schemas, rosbag2
``message_definitions``); a type the bag does not define is taken from a ``msg_dir`` folder of
``.msg`` files, then from a standard typestore: the one named by the user, else the bag's ROS
distro (rosbag2 metadata), else ROS 1 Noetic for ROS 1 bags and ROS 2 Humble for ROS 2 ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import suppress
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore

from pipeline.errors import BagError, IngestOptionError, UnknownTypeError

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = ["Encoding", "build_typestore", "fallback_store", "full_msgtype", "types_from_msg_dir"]

#: How a recording serialises its messages: ROS 1, or CDR (ROS 2 and MCAP).
Encoding = Literal["ros1", "cdr"]


def fallback_store(path: Path, name: str | None, *, ros1: bool) -> Typestore:
    """The standard typestore for types the bag does not define."""
    if name is not None:
        try:
            return _get_typestore(Stores(name.lower()))
        except ValueError as err:
            known = ", ".join(s.value for s in Stores)
            msg = f"unknown typestore {name!r}; use one of: {known}"
            raise BagError(msg) from err
    distro = _ros_distro(path)
    if distro is not None:
        with suppress(ValueError):
            return _get_typestore(Stores(f"ros2_{distro.lower()}"))
    return _get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _ros_distro(path: Path) -> str | None:
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None
    for line in meta.read_text(errors="replace").splitlines():
        key, _, value = line.strip().partition(":")
        if key == "ros_distro" and value.strip():
            return value.strip().strip("'\"")
    return None


def types_from_msg_dir(msg_dir: Path) -> Typesdict:
    """Types from ``DIR/pkg/msg/Name.msg`` (or ``DIR/pkg/Name.msg``) files."""
    if not msg_dir.is_dir():
        msg = f"msg_dir={str(msg_dir)!r} is not a folder; give a folder of pkg/msg/Name.msg files"
        raise IngestOptionError("msg_dir", msg)
    types: Typesdict = {}
    for file in sorted(msg_dir.rglob("*.msg")):
        pkg = file.parent.parent.name if file.parent.name == "msg" else file.parent.name
        try:
            types.update(get_types_from_msg(file.read_text(), f"{pkg}/msg/{file.stem}"))
        except TypesysError as err:
            msg = f"cannot parse the message definition {str(file)!r}: {err}; fix the .msg file"
            raise BagError(msg) from err
    return types


def full_msgtype(name: str) -> str:
    """A message type as ``pkg/msg/Name``: a ROS 1 ``pkg/Name`` gets its ``msg/``."""
    pkg, _, rest = name.partition("/")
    return name if rest.startswith("msg/") else f"{pkg}/msg/{rest}"


def build_typestore(
    definitions: Sequence[tuple[str, str, str]],
    fallback: Typestore,
    extra: Typesdict,
    path: Path,
    needed: set[str],
) -> Typestore:
    """A typestore: the bag's own definitions, then ``msg_dir`` types, then (only when a type of
    the bag is still missing: registering a whole store is slow) the fallback store."""
    types: Typesdict = {}
    for msgtype, form, text in definitions:
        try:
            if form == "msg":
                types.update(get_types_from_msg(text, msgtype))
            elif form == "idl":
                sep = "=" * 80 + "\n"
                parts = text.split(sep)[1:] if text.startswith(f"{sep}IDL: ") else [text]
                for part in parts:
                    types.update(
                        get_types_from_idl(
                            part.split("\n", 1)[1] if part.startswith("IDL: ") else part
                        )
                    )
        except TypesysError as err:
            msg = (
                f"{str(path)!r}: the bag's definition of {msgtype!r} does not parse ({err}); "
                "give it with msg_dir=DIR"
            )
            raise UnknownTypeError(msg) from err
    for name, definition in extra.items():
        types.setdefault(name, definition)
    if needed - types.keys() - {"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"}:
        for name, definition in fallback.fielddefs.items():
            types.setdefault(name, definition)
    store = _get_typestore(Stores.EMPTY)
    store.register(types)
    return store
