# Table of contents (Jupyter Book 1.x)
format: jb-book
root: book/intro
parts:
  - caption: Foundations
    chapters:
      - file: book/conventions
      - file: book/recordings-and-twin
  - caption: The survey
    chapters:
      - file: book/reviews-and-scope
      - file: book/kinematics-and-constraints
      - file: book/sensor-fusion
      - file: book/common-issues
      - file: book/assessment
      - file: book/survey-in-numbers
      - file: book/glossary
  - caption: Reproducing the paper
    chapters:
      - file: book/paper-numbers
  - caption: The methods
    chapters:
      - file: book/method1-kf-quest
      - file: book/method2-quaternion-ekf
      - file: book/method3-complementary
      - file: book/method4-chain-ekf
      - file: book/method5-dh-ukf
      - file: book/method6-smoother
  - caption: Comparison
    chapters:
      - file: book/all-methods
      - file: book/limits
  - caption: Your own data
    chapters:
      - file: book/own-recordings
  - caption: Teaching
    chapters:
      - file: book/teaching
  - caption: Reference
    chapters:
      - file: book/api
        sections:
          # one page per module, written by autosummary at build time (git-ignored)
          - glob: book/_api/*
  - caption: Back matter
    chapters:
      - file: book/bibliography
