"""Campaign presets shipped with sdhs (`sdhs campaign list`)."""
