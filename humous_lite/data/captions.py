"""Captions for synthetic motions: templates with paraphrases, and HumanML3D's ``word/POS`` tokens.

Every caption is built from the same action description as its motion, so it carries the motion's
action labels (``Caption.labels``) and later tests can check text adherence. HumanML3D tags its
words with spaCy's ``en_core_web_sm`` (NOUN and VERB lemmatised, "left" kept as is); we cannot ship a
tagger, so :func:`tokenize` uses a small lexicon that covers every word the templates produce
(unknown words are tagged NOUN, as a placeholder), which gives the same file format.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

SUBJECTS = ("a person", "the person", "someone", "a man", "a woman", "a figure", "the man", "the woman", "a human")

#: word -> (POS, lemma); the lemma is written for nouns and verbs, as HumanML3D does
LEXICON: dict[str, tuple[str, str]] = {}


def _add(pos: str, words: str, lemmas: dict | None = None):
    for w in words.split():
        LEXICON[w] = (pos, (lemmas or {}).get(w, w))


_add("DET", "a an the their his her both each")
_add("NOUN", "person man woman figure human someone hand hands arm arms foot feet leg legs line curve circle "
     "zigzag pattern chair spot place side direction head object something air front shelf left right arc "
     "kick jump dance time step position ground hello turn floor beat way seat body")
_add("VERB", "walks walk runs jogs strides steps turns spins twirls jumps hops sits stands crouches squats "
     "kicks reaches grabs waves raises lifts puts dances sways holds moves goes circles zigzags "
     "walking running waving raising holding moving reaching stepping dancing raised lifted swinging "
     "is does picks squatting lowers",
     {"walks": "walk", "runs": "run", "jogs": "jog", "strides": "stride", "steps": "step", "turns": "turn",
      "spins": "spin", "twirls": "twirl", "jumps": "jump", "hops": "hop", "sits": "sit", "stands": "stand",
      "crouches": "crouch", "squats": "squat", "kicks": "kick", "reaches": "reach", "grabs": "grab",
      "waves": "wave", "raises": "raise", "lifts": "lift", "puts": "put", "dances": "dance", "sways": "sway",
      "holds": "hold", "moves": "move", "goes": "go", "circles": "circle", "zigzags": "zigzag",
      "walking": "walk", "running": "run", "waving": "wave", "raising": "raise", "holding": "hold",
      "moving": "move", "reaching": "reach", "stepping": "step", "dancing": "dance", "raised": "raise",
      "lifted": "lift", "swinging": "swing", "is": "be", "does": "do", "picks": "pick", "squatting": "squat",
      "lowers": "lower"})
_add("NOUN", "hands arms feet legs times", {"hands": "hand", "arms": "arm", "feet": "foot", "legs": "leg",
                                          "times": "time"})
_add("VERB", "using curving comes gets takes", {"using": "use", "curving": "curve", "comes": "come", "gets": "get",
                                               "takes": "take"})
_add("ADV", "forward forwards backward backwards sideways slowly quickly briskly fast around back up down "
     "then again twice once straight ahead overhead high low gently quick slow counterclockwise clockwise "
     "in place")
_add("ADP", "in to with on of along at above over from into for while by towards")
_add("ADJ", "full little small big quick fast slow circular straight left right leftward rightward "
     "high low simple short wide both")
_add("CCONJ", "and or")
_add("PRON", "they them it")
_add("NUM", "one two three")
_add("PART", "'s")

# "left" and "right" are ambiguous; spaCy tags them by context. We keep HumanML3D's convention of never
# lemmatising "left" and tag the pair as ADJ before a noun, NOUN otherwise (see ``tokenize``).


@dataclass
class Caption:
    """One annotation line: ``text#tokens#start#end``; ``start = end = 0`` means the whole clip."""

    text: str
    labels: frozenset = field(default_factory=frozenset)
    start: float = 0.0
    end: float = 0.0

    def tokens(self) -> list[str]:
        return tokenize(self.text)

    def line(self) -> str:
        return f"{self.text}#{' '.join(self.tokens())}#{self.start:.1f}#{self.end:.1f}"


def tokenize(text: str) -> list[str]:
    """HumanML3D-style tokens ``word/POS`` (lower case, '-' removed, punctuation dropped)."""
    words = re.findall(r"[a-z']+", text.lower().replace("-", ""))
    out = []
    for i, w in enumerate(words):
        pos, lemma = LEXICON.get(w, ("NOUN", w))
        if w in ("left", "right"):
            nxt = words[i + 1] if i + 1 < len(words) else ""
            pos = "ADJ" if LEXICON.get(nxt, ("",))[0] == "NOUN" else "NOUN"
            lemma = w
        word = lemma if pos in ("NOUN", "VERB") else w
        out.append(f"{word}/{pos}")
    return out


def pick(rng: np.random.Generator, options):
    """One random element of a non-empty sequence."""
    return options[int(rng.integers(len(options)))]


def side_word(side: int) -> str:
    return "left" if side == 0 else "right"


def hand_phrase(rng, side: int | None) -> str:
    """'with the left hand', 'with his right arm', ..., or 'with both hands' for ``side=None``."""
    if side is None:
        return pick(rng, ["with both hands", "with both arms", "using both hands"])
    s = side_word(side)
    # no his/her: the subject ("a man", "someone") is drawn separately, and must not disagree
    return pick(rng, [f"with the {s} hand", f"with the {s} arm", f"with their {s} hand", f"using the {s} hand",
                      f"with their {s} arm"])


def foot_phrase(rng, side: int) -> str:
    s = side_word(side)
    return pick(rng, [f"with the {s} foot", f"with the {s} leg", f"with their {s} foot", f"using the {s} leg"])
