"""The bottom layer every job shares: where things live (:mod:`.paths`), result files
(:mod:`.results`: Parquet, metrics.json, atomic writes) and the host builds of the firmware's
portable C (:mod:`.control_lib`).  Imports nothing from the packages above it."""
