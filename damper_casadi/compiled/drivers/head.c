
#include <stdlib.h>
#include <string.h>
#include "%(header)s"

typedef long long int ll;

static int work_of(int (*work)(ll*, ll*, ll*, ll*), ll* n) {
  return work(n, n + 1, n + 2, n + 3);
}
