# Fill the prediction cache; add after a backbone config:
#   tracs predict --config configs/reference.yaml --config configs/predict.yaml \
#     --model.checkpoint_path runs/fit-ReferenceForecaster/version_0/checkpoints/best.ckpt
# Killing the run and starting it again resumes: finished chunks are skipped.
trainer:
  callbacks:
    - class_path: tracs_plugins.lightning.PredictionCacheWriter
      init_args:
        cache_dir: runs/cache/val
data:
  predict_split: val
return_predictions: false
