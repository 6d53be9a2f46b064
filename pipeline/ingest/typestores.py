"""The typestores that decode a recording's messages (see :mod:`metanav.pipeline.ingest.bags`).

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

from metanav.pipeline.errors import BagError, IngestOptionError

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
) -> tuple[Typestore, dict[str, str]]:
    """A typestore: the bag's own definitions, then ``msg_dir`` types, then (only when a type of
    the bag is still missing: registering a whole store is slow) the fallback store; and the
    types whose definition in the bag does not parse or contradicts another (type -> why).

    Such a definition (damaged, or of a type no reader here needs, such as a service event) is
    left out, not raised: it matters only if its topic is read, and
    :meth:`metanav.pipeline.ingest.recording.Recording.require_type` then names it. Nor is it
    replaced from the fallback store: a damaged definition is not silently swapped for a standard
    one.
    """
    store = _get_typestore(Stores.EMPTY)
    unparsed: dict[str, str] = {}
    for msgtype, form, text in definitions:
        try:
            types = _parse(form, text, msgtype)
            store.register(types)
        except (TypesysError, ValueError, KeyError, IndexError) as err:
            unparsed.setdefault(msgtype, _first_line(err))
    known = set(store.fielddefs)
    rest = {n: d for n, d in extra.items() if n not in known}
    if needed - known - rest.keys() - unparsed.keys():
        for name, definition in fallback.fielddefs.items():
            if name not in known and name not in unparsed:
                rest.setdefault(name, definition)
    store.register(rest)  # no name of it is in the store: nothing to contradict
    return store, unparsed


def _parse(form: str, text: str, msgtype: str) -> Typesdict:
    if form == "msg":
        return get_types_from_msg(text, msgtype)
    types: Typesdict = {}
    sep = "=" * 80 + "\n"
    parts = text.split(sep)[1:] if text.startswith(f"{sep}IDL: ") else [text]
    for part in parts:
        types.update(
            get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ") else part)
        )
    return types


def _first_line(err: BaseException, limit: int = 120) -> str:
    """The cause, on one line: rosbags quotes a whole definition that does not parse."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    line = lines[0] if lines else type(err).__name__
    if line == "Could not parse:" and len(lines) > 2 and lines[2].isdigit():
        line = f"it cannot be parsed at character {lines[2]}"  # the lines between quote it
    return line if len(line) <= limit else line[: limit - 3] + "..."
