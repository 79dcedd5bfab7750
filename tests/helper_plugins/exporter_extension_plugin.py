"""Test exporters whose extensions cannot be theirs: one the built-in CSV exporter writes
(a file's extension chooses its exporter), and one not a lower-case extension with its dot;
and a third whose own extension is fine."""

from typing import ClassVar

from bayesmotion.hookspecs import hookimpl
from bayesmotion.plugins.csv_export import CsvExporter


class SecondCsv(CsvExporter):
    name: ClassVar[str] = "second_csv"


class ShoutingExporter(CsvExporter):
    name: ClassVar[str] = "shouting"
    extension: ClassVar[str] = "XYZ"


class TsvExporter(CsvExporter):
    name: ClassVar[str] = "tsv_like"
    extension: ClassVar[str] = ".tsv"


@hookimpl
def bayesmotion_plugins():
    return [SecondCsv, ShoutingExporter, TsvExporter]
