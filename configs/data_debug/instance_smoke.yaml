# @package data
defaults:
  - crops_smoke
