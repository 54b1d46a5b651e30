Signature: 8a477f597d28d172789f06886806bc55
# This file is a cache directory tag created by chainsym: this folder holds chainsym's build cache (chainsym generate, chainsym prune).
