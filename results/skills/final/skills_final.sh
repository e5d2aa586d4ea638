#!/bin/bash
cd /work/main
start=$(date +%s)
echo "start $(date) commit $(git rev-parse --short HEAD)"
.venv/bin/workbench experiment skills --scale cpu --run-dir runs/skills-pfdaxis
echo "rc $? end $(date) wall $(( $(date +%s) - start )) s"
