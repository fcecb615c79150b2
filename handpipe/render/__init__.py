"""The render stage: headless images and video (OSMesa), rerun logs, plots and reports."""
