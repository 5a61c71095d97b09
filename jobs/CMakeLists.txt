# jobs: what runs trained models (track, mine, the evaluations) and the demo, which also trains
# and exports; the command's subcommands call these.
airtrack_library(airtrack_jobs TORCH DEPS airtrack_export airtrack_train airtrack_recipe airtrack_pipeline airtrack_eval airtrack_models airtrack_synth airtrack_data airtrack_core)
