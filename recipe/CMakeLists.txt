# recipe: the typed configs of the three training runs, as their checkpoints carry them.
airtrack_library(airtrack_recipe TORCH DEPS airtrack_pipeline airtrack_eval airtrack_models airtrack_losses airtrack_data airtrack_core)
