"""Train/test splits by sequence: leave-one-sequence-out, or named test sequences."""

from __future__ import annotations

from dataclasses import dataclass

from bayesmotion.errors import ConfigError


@dataclass(frozen=True)
class Fold:
    train: tuple[str, ...]
    test: tuple[str, ...]


def make_folds(sequences: list[str], mode: str, test: list[str]) -> list[Fold]:
    """The folds of an experiment over ``sequences``.

    ``leave_one_out``: one fold per sequence (or per sequence in ``test``, when given), tested
    on it and trained on all the others. ``named``: one fold tested on ``test``.
    """
    unknown = [name for name in test if name not in sequences]
    if unknown:
        raise ConfigError("split.test", f"unknown sequence(s) {unknown}; the source has "
                                        f"{', '.join(sequences)}")
    if len(sequences) < 2:
        raise ConfigError("source", f"a train/test split needs at least 2 sequences, the "
                                    f"source gave {len(sequences)}: {sequences}")
    if mode == "leave_one_out":
        held_out = test or sequences
        return [Fold(tuple(s for s in sequences if s != name), (name,)) for name in held_out]
    if mode == "named":
        if not test:
            raise ConfigError("split.test", "split.mode=named needs the test sequences, "
                                            "e.g. split.test=[walk]")
        train = tuple(s for s in sequences if s not in test)
        if not train:
            raise ConfigError("split.test", "every sequence is a test sequence; none is left "
                                            "to train the prior")
        return [Fold(train, tuple(test))]
    raise ConfigError("split.mode", f"unknown mode '{mode}'")
