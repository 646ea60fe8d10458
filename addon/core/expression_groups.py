"""The expression sliders in the groups animators look for — brows, eyes, cheeks, nose, jaw,
mouth, tongue, then other — from the expressions' names: ARKit's and ICT-FaceKit's
(`browInnerUp`, `eyeBlink_L`, `PupilDilate_L`, `cheekRaiser_R`, `mouthSmile_L`, `tongueOut`), the
procedural database's (`brow_raise`, `eye_blink`, `smile`, `lips_press`) and whatever a user's
data calls them, where a word of the table fits. The one table of the grouping (the panel only
draws it). Pure Python (no bpy), so it is tested without Blender."""

# (group, words): a name belongs to the first group one of whose words starts it (ignoring case),
# else to the first group one of whose words it contains (`blink` in `left_blink`), else to OTHER.
# Starting wins over containing: `cheekSquint_L` is a cheek, not an eye.
GROUPS = (
    ("Brows", ("brow",)),
    ("Eyes", ("eye", "pupil", "blink", "wink", "squint", "gaze", "lid")),
    ("Cheeks", ("cheek",)),
    ("Nose", ("nose", "nostril", "sneer")),
    ("Jaw", ("jaw", "chin")),
    ("Mouth", ("mouth", "lip", "smile", "frown", "pucker", "funnel", "kiss", "dimple")),
    ("Tongue", ("tongue",)),
)
OTHER = "Other"
ORDER = tuple(name for name, _ in GROUPS) + (OTHER,)


def group_of(expression):
    """The group of one expression name."""
    name = expression.lower()
    for group, words in GROUPS:
        if name.startswith(words):
            return group
    for group, words in GROUPS:
        if any(word in name for word in words):
            return group
    return OTHER


def grouped(expressions):
    """[(group, [slider index, …])] in ORDER, the groups that have sliders only, each group's
    sliders in the model's order."""
    members = {group: [] for group in ORDER}
    for i, name in enumerate(expressions):
        members[group_of(name)].append(i)
    return [(group, members[group]) for group in ORDER if members[group]]
