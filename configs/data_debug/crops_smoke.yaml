# @package data
# Smoke-test size of the crop datasets: 8 scenes of 64x48 pixels (one instance per category for
# category-level data), kept apart from the full dataset under data/smoke/.
sources:
  synthetic:
    root: ${paths.data_dir}/smoke/${name}
    generate:
      num_scenes: 8
      workers: 1
      progress: false
      dataset:
        image_size: [48, 64]
        camera: {fx: 57.75, fy: 57.75, cx: 31.5, cy: 23.5}
        models:
          train_instances: 1
          test_instances: 1
        splits: {train: 0.5, val: 0.25, test: 0.25}
crop:
  min_box_size: 4
  min_visible_fraction: 0.05
batch_size: 4
eval_batch_size: 8
epoch_size: 16
num_workers: 0
