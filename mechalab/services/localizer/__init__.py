"""The overhead camera localizer service."""
