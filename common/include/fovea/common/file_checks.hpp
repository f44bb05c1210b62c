#pragma once
// Checks on files a daemon needs before it starts: present and readable, and for secrets (keys)
// not accessible by group or others. Each failure is an InputError naming the file and its role.
#include <string>

namespace fovea {

/// Throws InputError "<path>: <what> not found" when `path` does not exist or is not a regular
/// file, "<path>: cannot read <what>" when it cannot be opened. `what` names the role ("CA file").
void require_readable_file(const std::string& path, const std::string& what);

/// require_readable_file, and throws InputError "<path>: <what> is accessible by group or others
/// (chmod 600 it)" when its mode grants any access to group or others (a secret another local user
/// could copy; the daemon refuses to start with it).
void require_private_file(const std::string& path, const std::string& what);

}  // namespace fovea
