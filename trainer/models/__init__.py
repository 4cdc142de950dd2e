"""The agents' networks: SoundSpaces AV-Nav encoders, the fusion modules, the recurrent policy."""
