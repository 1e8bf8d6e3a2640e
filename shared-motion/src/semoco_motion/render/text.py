"""Text in the renderer's panels: pillow's default font at a size, measured and word-wrapped."""

from __future__ import annotations

from PIL import ImageFont

__all__ = ["line_height", "load_font", "text_width", "wrap"]


def load_font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):
        # pillow < 10.1 (or without FreeType): only the fixed-size bitmap font
        return ImageFont.load_default()


def text_width(font: ImageFont.ImageFont | ImageFont.FreeTypeFont, text: str) -> float:
    if hasattr(font, "getlength"):
        return float(font.getlength(text))
    box = font.getbbox(text)
    return float(box[2] - box[0])


def line_height(font: ImageFont.ImageFont | ImageFont.FreeTypeFont) -> int:
    box = font.getbbox("Ag|")
    return int(box[3]) + 3


def wrap(
    text: str, font: ImageFont.ImageFont | ImageFont.FreeTypeFont, width: float, max_lines: int
) -> list[str]:
    """Greedy word wrap to ``width`` pixels; words longer than a line are split;
    more than ``max_lines`` lines end in "..."."""
    lines: list[str] = []
    current = ""
    for word in text.split():
        trial = f"{current} {word}" if current else word
        if text_width(font, trial) <= width:
            current = trial
            continue
        if current:
            lines.append(current)
        while len(word) > 1 and text_width(font, word) > width:
            cut = len(word) - 1
            while cut > 1 and text_width(font, word[:cut]) > width:
                cut -= 1
            lines.append(word[:cut])
            word = word[cut:]
        current = word
    if current:
        lines.append(current)
    if len(lines) > max_lines:
        lines = lines[:max_lines]
        last = lines[-1]
        while last and text_width(font, last + "...") > width:
            last = last[:-1]
        lines[-1] = last.rstrip() + "..."
    return lines
