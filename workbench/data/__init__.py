"""Task-side data: demonstration episodes as the learner sees them, and context-chunk samples."""
