"""Reads exohal's study tables (`exohal eval --table DIR`) as a lab would:
with pyarrow (the columns and their types are checked here) and with
DuckDB's SQL (the pooled per-class precision of the per-step decisions).
Prints one JSON object for tests/study.rs to compare with eval's own
figures."""

import json
import sys
from pathlib import Path

import duckdb
import pyarrow as pa
import pyarrow.parquet as pq

tables = Path(sys.argv[1])
steps = pq.read_table(tables / "steps.parquet")
runs = pq.read_table(tables / "runs.parquet")

expected_steps = {
    "file": pa.string(),
    "leg": pa.string(),
    "step": pa.uint64(),
    "t_start_s": pa.float64(),
    "t_end_s": pa.float64(),
    "truth": pa.string(),
    "decided": pa.string(),
    "correct": pa.bool_(),
    "gain_rad": pa.float64(),
    "vote_IS": pa.float64(),
    "vote_LG": pa.float64(),
    "vote_DS": pa.float64(),
    "fallback_start": pa.bool_(),
    "stride_s": pa.float64(),
    "cadence_steps_per_min": pa.float64(),
    "peak_swing_velocity_rad_s": pa.float64(),
    "sparc": pa.float64(),
}
for name, kind in expected_steps.items():
    field = steps.schema.field(name)
    assert field.type == kind, f"steps.{name}: {field.type}, expected {kind}"
assert steps.schema.names == list(expected_steps), steps.schema.names

for name, kind in {
    "file": pa.string(),
    "profile": pa.string(),
    "mode": pa.string(),
    "seed": pa.uint64(),
    "duration_s": pa.float64(),
    "steps": pa.uint64(),
    "precision_IS": pa.float64(),
    "precision_LG": pa.float64(),
    "precision_DS": pa.float64(),
    "changes_LG_IS": pa.uint64(),
    "before_LG_IS": pa.float64(),
    "after_LG_IS": pa.float64(),
    "sparc_IS": pa.float64(),
    "sparc_LG": pa.float64(),
    "cadence_steps_per_min_LG": pa.float64(),
    "cost_of_transport_LG": pa.float64(),
}.items():
    field = runs.schema.field(name)
    assert field.type == kind, f"runs.{name}: {field.type}, expected {kind}"

classes = steps.column("truth").to_pylist() + steps.column("decided").to_pylist()
assert set(classes) <= {"IS", "LG", "DS"}, set(classes)
assert set(steps.column("leg").to_pylist()) <= {"left", "right"}

con = duckdb.connect()
rows = con.execute(
    """
    SELECT decided,
           count(*) FILTER (WHERE truth = decided)::DOUBLE / count(*) AS step_precision
    FROM read_parquet(?)
    GROUP BY decided
    """,
    [str(tables / "steps.parquet")],
).fetchall()
precision = {c: None for c in ("IS", "LG", "DS")}
for decided, p in rows:
    precision[decided] = p

per_run = {}
for r in runs.to_pylist():
    per_run[r["file"]] = {
        "precision_IS": r["precision_IS"],
        "precision_LG": r["precision_LG"],
        "precision_DS": r["precision_DS"],
        "mode": r["mode"],
    }

print(
    json.dumps(
        {
            "sql_precision": precision,
            "steps_rows": steps.num_rows,
            "runs_rows": runs.num_rows,
            "runs": per_run,
        }
    )
)
