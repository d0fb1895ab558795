"""kinesics: responsive listening body language for animated characters.

Learns from a capture of a person listening to speech (BVH motion + WAV audio) how that
person's body responds to a voice, then drives a character that responds the same way to a
new voice (Gillies, Pan, Slater & Shawe-Taylor, "Responsive Listening Behavior", 2008).
"""

from kinesics.errors import KinesicsError

__version__ = "0.1.0"

__all__ = ["KinesicsError", "__version__"]
