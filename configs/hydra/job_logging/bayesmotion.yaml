# bayesmotion's job logging: Hydra's console format, with control characters in messages
# escaped (marker names and labels come from input files). No file handler here: Hydra
# would open it in the run directory before the run has locked that folder; the run adds
# run.log inside its staging folder itself (framework/pipeline/logs.py), so it is committed with
# the run's other files.
version: 1
formatters:
  escaping:
    (): bayesmotion.pipeline.logs.EscapingFormatter
    fmt: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: escaping
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
