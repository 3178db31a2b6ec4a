"""The asyncio flight runtime: clocks, loops, the TaskGroup that owns them, and the CLI glue."""
