"""A campaign's directory: the row journal, the Parquet table, the saved inputs.

``DIR/``
  ``campaign.yaml`` and ``missions/NN-<name>.yaml``: the campaign and its base missions as
  flown (``sweep replay`` and ``--resume`` read these, so an index keeps its meaning);
  ``campaign.json``: hash, flights, runs (executor, workers, start and end, flights flown);
  ``rows.jsonl``: one JSON row per finished flight, appended and flushed as each lands (a
  Ctrl-C or a killed campaign loses at most the flights in the air);
  ``results.parquet``: the table, one row per flight (index order), rewritten at the end of
  each run; ``logs/NNNNNN/``: full logs of the failures and the worst flights.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

JOURNAL = "rows.jsonl"
TABLE = "results.parquet"
META = "campaign.json"
PARAM_PREFIX = "p_"
# Fixed columns in table order: (name, arrow type). Parameters follow as p_<name>.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("index", "int64"), ("draw", "int64"), ("cell", "int64"), ("mission", "string"), ("seed", "int64"),
    ("outcome", "string"), ("exit_code", "int64"), ("message", "string"), ("failsafes", "string"),
    ("n_failsafes", "int64"), ("safe_actions", "string"), ("expect_failures", "int64"),
    ("end_mode", "string"),
    ("rmse_x_m", "float64"), ("rmse_y_m", "float64"), ("rmse_z_m", "float64"),
    ("max_err_x_m", "float64"), ("max_err_y_m", "float64"), ("max_err_z_m", "float64"),
    ("rmse_true_x_m", "float64"), ("rmse_true_y_m", "float64"), ("rmse_true_z_m", "float64"),
    ("max_err_true_x_m", "float64"), ("max_err_true_y_m", "float64"), ("max_err_true_z_m", "float64"),
    ("max_excursion_m", "float64"), ("touchdown_speed_m_s", "float64"), ("hard_landing", "bool"),
    ("flight_time_s", "float64"), ("wall_time_s", "float64"), ("attempts", "int64"), ("worker", "string"),
    ("log_dir", "string"),
)  # fmt: skip
# Columns that differ between two runs of the same flight (where and how long, not what).
RUN_COLUMNS = ("wall_time_s", "worker", "log_dir", "attempts")


def append_row(fh: Any, row: dict[str, Any]) -> None:
    fh.write(json.dumps(row, sort_keys=True) + "\n")
    fh.flush()


def read_journal(directory: Path) -> dict[int, dict[str, Any]]:
    """Rows by index; a truncated last line (a kill mid-write) is dropped; a later row for the
    same index (a retry recorded after a resume) wins."""
    p = directory / JOURNAL
    rows: dict[int, dict[str, Any]] = {}
    if not p.exists():
        return rows
    with open(p, encoding="utf-8") as fh:
        for line in fh:
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(r, dict) and isinstance(r.get("index"), int):
                rows[r["index"]] = r
    return rows


def flat(row: dict[str, Any], param_names: list[str]) -> dict[str, Any]:
    """A journal row as a table row (parameters as p_<name> columns)."""
    out = {name: row.get(name) for name, _ in COLUMNS}
    params = row.get("params") or {}
    for n in param_names:
        out[PARAM_PREFIX + n] = params.get(n)
    return out


def _arrow_type(values: list[Any]) -> Any:
    import pyarrow as pa

    vals = [v for v in values if v is not None]
    if vals and all(isinstance(v, bool) for v in vals):
        return pa.bool_()
    if vals and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return pa.float64()
    return pa.string()


def write_table(
    directory: Path, rows: dict[int, dict[str, Any]], param_names: list[str], meta: dict[str, Any]
) -> Path:
    """``results.parquet`` from the rows (index order), with the campaign's hash as metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    flat_rows = [flat(rows[i], param_names) for i in sorted(rows)]
    fields = [pa.field(n, getattr(pa, t if t != "bool" else "bool_")()) for n, t in COLUMNS]
    for n in param_names:
        col = [r[PARAM_PREFIX + n] for r in flat_rows]
        typ = _arrow_type(col)
        if typ == pa.string():
            for r in flat_rows:
                v = r[PARAM_PREFIX + n]
                r[PARAM_PREFIX + n] = (
                    None if v is None else (str(v).lower() if isinstance(v, bool) else str(v))
                )
        fields.append(pa.field(PARAM_PREFIX + n, typ))
    for r in flat_rows:
        for k, v in r.items():
            if isinstance(v, float) and math.isnan(v):
                r[k] = None
    schema = pa.schema(fields, metadata={"campaign": json.dumps(meta, sort_keys=True)})
    table = pa.Table.from_pylist(flat_rows, schema=schema)
    out = directory / TABLE
    tmp = out.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    tmp.replace(out)
    return out


def read_table(directory: Path) -> list[dict[str, Any]]:
    """The table's rows as dicts (from the Parquet file; the journal if there is none yet)."""
    p = directory / TABLE
    if p.exists():
        import pyarrow.parquet as pq

        return list(pq.read_table(p).to_pylist())
    meta = read_meta(directory)
    rows = read_journal(directory)
    return [flat(rows[i], list(meta.get("parameters", {}))) for i in sorted(rows)]


def read_meta(directory: Path) -> dict[str, Any]:
    from flightstack.core.errors import ConfigError

    p = directory / META
    try:
        meta = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"not a campaign directory (no {META})", str(directory)) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read {META}: {exc}", str(directory)) from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{META} is not a JSON object", str(directory))
    return meta


def write_meta(directory: Path, meta: dict[str, Any]) -> None:
    p = directory / META
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(p)
