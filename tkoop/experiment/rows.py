"""The reproduction's chains (runs of Algorithm 1 or a baseline) and rows (what each table
row tracks), as typed specs."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Chain:
    """One run of :class:`IncrementalLearner`: a method with Algorithm 1's switches."""

    method: str
    data_increment: bool = True
    dimension_increment: bool = True
    iterate: bool = True  # False: a baseline, T(0) only


@dataclass(frozen=True)
class Row:
    """A row of the tables: which chain's model it tracks, and which iteration of it."""

    label: str
    chain: str | None = None  # None: a reference row (replay / ppo), no model
    select: str = "first"  # "track_converge" (the paper's rule), "first", "last"
    tuning: str | None = None  # learned through the MPC: learned_cost, control_aware, or
    # cost_and_model (recipes/reproduce/reproduce.py +variant=mpc_learning)
    demos: str = "references"  # a tuning row's demonstrations: the references' steps, or
    # "visited": DAgger, with the states the MPC visits labelled by the walking policy

    @property
    def tuning_key(self) -> str | None:
        """The name of a tuning row's learned model and weights (cache files)."""
        if self.tuning is None:
            return None
        return self.tuning + ("-dagger" if self.demos == "visited" else "")

    def tracking_key(self, name: str, iteration: int | None) -> str:
        """The tracking cache's name (``runs/tracking/<key>.pt``): rows that track the same
        model (say Ours and its last iteration, when TrackConverge picks the last) share
        one tracking."""
        if self.chain is None:
            return name
        return (f"{self.tuning_key}-" if self.tuning else "") + f"{self.chain}-T{iteration}"


CHAINS = {"incremental": Chain("incremental"),
          "no_data_increment": Chain("incremental", data_increment=False),
          "no_dim_increment": Chain("incremental", dimension_increment=False),
          **{m: Chain(m, False, False, iterate=False) for m in ("dkrl", "dkac", "dkuc", "nndm")}}
ROWS = {"incremental": Row("Ours", "incremental", "track_converge"),
        "incremental_t0": Row("Ours, T(0) only", "incremental", "first"),
        "incremental_all": Row("Ours, all increments (no TrackConverge)", "incremental", "last"),
        "no_data_increment": Row("Ours w/o Data.I.", "no_data_increment", "last"),
        "no_dim_increment": Row("Ours w/o Dim.I.", "no_dim_increment", "last"),
        "dkrl": Row("DKRL", "dkrl"), "dkac": Row("DKAC", "dkac"), "dkuc": Row("DKUC", "dkuc"),
        "nndm": Row("NNDM", "nndm"), "replay": Row("replay (reference actions)"),
        "incremental_learned_cost": Row("Ours + learned cost", "incremental", "track_converge",
                                        tuning="learned_cost"),
        "incremental_control_aware": Row("Ours + control-aware fine-tuning", "incremental",
                                         "track_converge", tuning="control_aware"),
        "incremental_cost_and_model": Row("Ours + learned cost and model", "incremental",
                                          "track_converge", tuning="cost_and_model"),
        "incremental_learned_cost_dagger": Row("Ours + learned cost (DAgger)", "incremental",
                                               "track_converge", tuning="learned_cost",
                                               demos="visited"),
        "incremental_control_aware_dagger": Row("Ours + control-aware fine-tuning (DAgger)",
                                                "incremental", "track_converge",
                                                tuning="control_aware", demos="visited"),
        "ppo": Row("ppo (reference policy)")}
LABELS = {name: row.label for name, row in ROWS.items()}
