"""Reading a URDF from a file path or from the XML itself (the ROS robot_description way).

Plain xml.etree, no Pinocchio: shared by model.py and by the Pinocchio-free oracles (chain.py).
"""

from __future__ import annotations

from pathlib import Path
import xml.etree.ElementTree as ET

from rv12l_dynamics.errors import ModelError


def read_urdf(source: str | Path) -> tuple[str, ET.Element]:
    """The URDF's XML text and its parsed <robot> root, from a path or the XML itself.

    Raises:
        ModelError: the file is missing or unreadable, or the text is not a URDF.
    """
    if isinstance(source, str) and source.lstrip().startswith('<'):
        xml = source
    else:
        path = Path(source)
        try:
            xml = path.read_text(encoding='utf-8')
        except FileNotFoundError as err:
            raise ModelError(f'URDF file not found: {path}') from err
        except OSError as err:
            raise ModelError(f'URDF file cannot be read: {path}: {err.strerror}') from err
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ModelError(f'URDF does not parse as XML: {err}') from err
    if root.tag != 'robot':
        raise ModelError(f'URDF root element must be <robot>, got <{root.tag}>')
    return xml, root
