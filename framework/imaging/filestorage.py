"""OpenCV FileStorage files (YAML and XML), read without OpenCV's reader.

OpenCV's own ``cv2.FileStorage`` aborts the whole process (a failed C++ assertion) on some
damaged files, which no ``try`` can catch; a calibration file from a user must get one clear
error instead. The format is small: a map of named values, each a number, a string, a
sequence, a map, or a matrix (``!!opencv-matrix`` in YAML, ``type_id="opencv-matrix"`` in
XML) with ``rows``, ``cols``, ``dt`` and its ``data`` row by row. PyYAML and the standard
library's XML parser read the syntax; this module turns matrices into arrays and refuses
what is not FileStorage, naming the file (and, for YAML and XML syntax, the line).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import Any

import numpy as np

from bayesmotion.errors import DataError

#: Matrix elements a calibration value may have (a 3 x 3 intrinsics matrix has 9).
MAX_MATRIX_ELEMENTS = 10_000


def _matrix(value: Any, path: Path, where: str) -> np.ndarray:
    if not isinstance(value, dict) or not {"rows", "cols", "data"} <= set(value):
        raise DataError(path, f"{where}: a matrix needs rows, cols and data")
    rows, cols = value["rows"], value["cols"]
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
               for n in (rows, cols)) or rows * cols > MAX_MATRIX_ELEMENTS:
        raise DataError(path, f"{where}: rows and cols must be whole numbers (at most "
                              f"{MAX_MATRIX_ELEMENTS} elements)")
    data = value["data"]
    if isinstance(data, str):
        data = data.split()
    if not isinstance(data, list) or len(data) != rows * cols:
        raise DataError(path, f"{where}: {rows} x {cols} needs {rows * cols} numbers")
    try:
        numbers = np.array([float(v) for v in data], dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, f"{where}: the data are not all numbers") from None
    return numbers.reshape(rows, cols)


def _yaml_values(text: str, path: Path) -> dict[str, Any]:
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader with OpenCV's matrix tag."""

    def matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
        return {"__matrix__": loader.construct_mapping(node, deep=True)}

    Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    # OpenCV writes "%YAML:1.0" (older) or "%YAML 1.2", which PyYAML (YAML 1.1) refuses.
    text = re.sub(r"\A\s*%YAML[: ]\S*\s*\n", "", text)
    try:
        data = yaml.load(text, Loader=Loader)      # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        problem = getattr(exc, "problem", None) or "not valid YAML"
        raise DataError(path, f"not valid YAML ({problem})", line=line) from None
    except (RecursionError, ValueError, TypeError) as exc:
        raise DataError(path, f"not valid YAML ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise DataError(path, "not OpenCV FileStorage: the top level is not a map of "
                              "named values")

    def convert(value: Any, where: str) -> Any:
        if isinstance(value, dict) and set(value) == {"__matrix__"}:
            return _matrix(value["__matrix__"], path, where)
        if isinstance(value, dict):
            return {str(k): convert(v, f"{where}.{k}") for k, v in value.items()}
        if isinstance(value, list):
            return [convert(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return value

    return {str(key): convert(value, str(key)) for key, value in data.items()}


def _xml_value(element: ElementTree.Element, path: Path, where: str) -> Any:
    if element.get("type_id") == "opencv-matrix":
        fields = {child.tag: (child.text or "").strip() for child in element}
        try:
            value = {"rows": int(fields.get("rows", "")), "cols": int(fields.get("cols", "")),
                     "data": fields.get("data", "")}
        except ValueError:
            raise DataError(path, f"{where}: rows and cols must be whole numbers") from None
        return _matrix(value, path, where)
    children = list(element)
    if children:
        if all(child.tag == "_" for child in children):
            return [_xml_value(child, path, f"{where}[{i}]") for i, child in enumerate(children)]
        return {child.tag: _xml_value(child, path, f"{where}.{child.tag}")
                for child in children}
    text = (element.text or "").strip()
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    parts = text.split()
    if len(parts) > 1:                      # a sequence written inline: "1. 2. 3."
        try:
            return [float(p) for p in parts]
        except ValueError:
            pass
    return text.strip('"')


def _xml_values(text: str, path: Path) -> dict[str, Any]:
    if "<!DOCTYPE" in text or "<!ENTITY" in text:
        raise DataError(path, "XML with a document type or entities is not OpenCV "
                              "FileStorage")
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        line = exc.position[0] if getattr(exc, "position", None) else None
        raise DataError(path, f"not valid XML ({str(exc).split(':')[0]})", line=line) \
            from None
    if root.tag != "opencv_storage":
        raise DataError(path, f"not OpenCV FileStorage: the root element is <{root.tag[:40]}>, "
                              f"not <opencv_storage>")
    return {child.tag: _xml_value(child, path, child.tag) for child in root}


def read_filestorage(path: Path, text: str) -> dict[str, Any]:
    """The named values of a FileStorage file's ``text`` (XML when it starts with ``<``)."""
    if text.lstrip().startswith("<"):
        return _xml_values(text, path)
    return _yaml_values(text, path)
