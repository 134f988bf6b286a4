"""The sampling set-up shared by every sampler: one place for the defaults they share."""

CFG_SCALE = 2.5  # classifier-free guidance scale of every sampler (MDM's and OmniControl's default)
